"""OME-Zarr pyramids converted and explored: the benchmark ``ome_zarr`` (``lfnet/bench/entries/ome_zarr.py``).

python scripts/bench_ome_zarr.py --side 512 --out runs/bench_ome_zarr.json
"""

from lfnet.bench.entries.ome_zarr import main

if __name__ == "__main__":
    main()
