"""Lighting a compact volume without a float32 gradient volume: the benchmark ``gradient_store``
(``lfnet/bench/entries/gradient_store.py``).

    python scripts/bench_gradient_store.py --side 512 --out runs/bench_gradient_store.json
"""

from lfnet.bench.entries.gradient_store import main

if __name__ == "__main__":
    main()
