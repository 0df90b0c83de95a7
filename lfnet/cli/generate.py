"""``lfnet-generate``: build a light-field data set with generalisation splits (docs/datasets.md).

A thin Hydra entry point over :func:`data_gen.generate.generate`::

    lfnet-generate preset=small out=data/small
    lfnet-generate info=true data.root=data/small
"""

from __future__ import annotations

from omegaconf import DictConfig, open_dict

from lfnet.config.hydra import run

__all__ = ["main"]


def _task(cfg: DictConfig) -> None:
    from data_gen.generate import generate
    from lfnet.config.hydra import output_dir

    with open_dict(cfg):
        cfg.out = str(output_dir(cfg))
    generate(cfg)


def main() -> None:
    """Console-script entry point."""
    run(_task, "generate")


if __name__ == "__main__":
    main()
