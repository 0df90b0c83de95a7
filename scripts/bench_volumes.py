"""Clinical-size volumes, time and memory to the first light field: the benchmark ``volumes``
(``lfnet/bench/entries/volumes.py``).

    python scripts/bench_volumes.py --sides 128 256 512 768 1024 --cold 512 --serve 512 --out runs/bench_volumes.json
"""

from lfnet.bench.entries.volumes import main

if __name__ == "__main__":
    main()
