"""Layered warping per layer budget K: the benchmark ``layers`` (``lfnet/bench/entries/layers.py``).

python scripts/bench_layers.py --out runs/bench_layers.json [--size 256] [--repeats 3] [--threads N]
"""

from lfnet.bench.entries.layers import main

if __name__ == "__main__":
    main()
