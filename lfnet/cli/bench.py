"""``lfnet-bench``: every stage timed side by side, with VTK on the same scenes; writes ``bench.json``.

A thin Hydra entry point over :func:`lfnet.evaluation.bench.run_benchmark` (``conf/bench.yaml``).
"""

from __future__ import annotations

from lfnet.config.hydra import run
from lfnet.evaluation.bench import run_benchmark as bench

__all__ = ["bench", "main"]


def main() -> None:
    run(bench, "bench")


if __name__ == "__main__":
    main()
