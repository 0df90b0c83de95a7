"""Sparse vs dense residual inference: the benchmark ``sparse_inference`` (``lfnet/bench/entries/sparse_inference.py``).

.venv/bin/python scripts/bench_sparse_inference.py --out runs/bench_sparse.json [--size 256] [--repeats 3]
"""

from lfnet.bench.entries.sparse_inference import main

if __name__ == "__main__":
    main()
