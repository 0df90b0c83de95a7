"""``lfnet-bench``: the benchmark suite (``list``, ``run NAME…``, ``tables``: :mod:`lfnet.bench.cli`), and, given
Hydra overrides instead, every stage timed side by side with VTK on the same scenes, writing ``bench.json``.

The Hydra form is a thin entry point over :func:`lfnet.evaluation.bench.run_benchmark` (``conf/bench.yaml``; the
suite's ``stages`` entry runs the same).
"""

from __future__ import annotations

import sys

from lfnet.config.hydra import run
from lfnet.evaluation.bench import run_benchmark as bench

__all__ = ["bench", "main"]


def main() -> None:
    from lfnet.bench.cli import COMMANDS
    from lfnet.bench.cli import main as suite

    if len(sys.argv) > 1 and sys.argv[1] in COMMANDS:
        raise SystemExit(suite(sys.argv[1:]))
    run(bench, "bench")


if __name__ == "__main__":
    main()
