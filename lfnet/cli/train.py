"""``lfnet-train``: train a residual network on warped light fields (a thin Hydra app over
:func:`lfnet.learn.train.train`; see ``docs/training.md``)::

    lfnet-train experiment=head_angular_edsr data.root=data/small/head
    lfnet-train experiment=head_ours debug=fdr data.root=data/tiny/head
    lfnet-train experiment=head_ours out=runs/ours ckpt_path=runs/ours/checkpoints/last.ckpt
"""

from __future__ import annotations

from lfnet.config.hydra import run
from lfnet.learn.train import train

__all__ = ["main"]


def main() -> None:
    """Console-script entry point."""
    run(train, "train")


if __name__ == "__main__":
    main()
