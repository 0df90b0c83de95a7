"""``lfnet-serve`` as a user sees it, in client and server mode: the benchmark ``serve``
(``lfnet/bench/entries/serve.py``; needs Debian's chromium and chromium-driver).

    python scripts/bench_serve.py --out runs/bench_serve.json [--poses 60] [--rate 20] [--no-lkg]
"""

from lfnet.bench.entries.serve import main

if __name__ == "__main__":
    main()
