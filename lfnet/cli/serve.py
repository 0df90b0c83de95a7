"""``lfnet-serve``: explore a volume live in the browser (a thin Hydra entry point over
:func:`lfnet.serve.run.serve`, ``conf/serve.yaml``)."""

from __future__ import annotations

from lfnet.config.hydra import run
from lfnet.serve.run import serve

__all__ = ["main", "serve"]


def main() -> None:
    run(serve, "serve")


if __name__ == "__main__":
    main()
