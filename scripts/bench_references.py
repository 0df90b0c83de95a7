"""Several reference views per reference count: the benchmark ``references`` (``lfnet/bench/entries/references.py``).

python scripts/bench_references.py --out runs/bench_references.json [--size 256] [--repeats 3] [--quick]
"""

from lfnet.bench.entries.references import main

if __name__ == "__main__":
    main()
