"""Lit pictures at coarse steps, shading on the surface: the benchmark ``shading`` (``lfnet/bench/entries/shading.py``).

Usage: ``python scripts/bench_shading.py --out bench_shading.json --baseline DIR [--quick]``; ``--table FILE``
prints the markdown table of ``docs/benchmarks.md``; ``--crop FILE.png`` also writes the forehead crop.
"""

from lfnet.bench.entries.shading import main

if __name__ == "__main__":
    raise SystemExit(main())
