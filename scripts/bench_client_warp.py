"""What the page's warp gives up against the server's: the benchmark ``client_warp``
(``lfnet/bench/entries/client_warp.py``).

    python scripts/bench_client_warp.py --out runs/bench_client_warp.json
"""

from lfnet.bench.entries.client_warp import main

if __name__ == "__main__":
    main()
