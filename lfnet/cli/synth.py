"""``lfnet-synth``: synthesise one light field from one ray-cast view and write everything a user looks at.

A thin Hydra entry point over :func:`lfnet.synth.run_synthesis` (``conf/synth.yaml``); the files it
writes are listed there.
"""

from __future__ import annotations

from lfnet.config.hydra import run
from lfnet.synth import run_synthesis as synth

__all__ = ["main", "synth"]


def main() -> None:
    run(synth, "synth")


if __name__ == "__main__":
    main()
