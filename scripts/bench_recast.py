"""Selective exact re-casting per budget: the benchmark ``recast`` (``lfnet/bench/entries/recast.py``).

python scripts/bench_recast.py --out runs/bench_recast.json [--size 256] [--repeats 3] [--no-vtk]
"""

from lfnet.bench.entries.recast import main

if __name__ == "__main__":
    main()
