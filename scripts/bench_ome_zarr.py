"""OME-Zarr pyramids converted and explored: the benchmark ``ome_zarr`` (``lfnet/bench/entries/ome_zarr.py``):
512³, 1024³ and 2048³ (procedural) pyramids, lfnet-synth whole and zoomed, auto vs level 0, lfnet-serve, Cranium.inv3.

python scripts/bench_ome_zarr.py --out runs/bench_ome_zarr.json
python scripts/bench_ome_zarr.py --sides 2048 --dir /tmp/big --keep --out runs/bench_ome_zarr_2048.json
"""

from lfnet.bench.entries.ome_zarr import main

if __name__ == "__main__":
    main()
