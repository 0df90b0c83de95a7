"""The predicted error, the check and the planner: the benchmark ``planner`` (``lfnet/bench/entries/planner.py``).

python scripts/bench_planner.py --out runs/bench_planner.json [--size 256] [--repeats 3] [--quick]
"""

from lfnet.bench.entries.planner import main

if __name__ == "__main__":
    raise SystemExit(main())
