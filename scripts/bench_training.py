"""Training and inference speed of every network config: the benchmark ``training``
(``lfnet/bench/entries/training.py``).

    .venv/bin/python scripts/bench_training.py --data /tmp/small/head --sizes 128 256 --out bench_training.json
"""

from lfnet.bench.entries.training import main

if __name__ == "__main__":
    main()
