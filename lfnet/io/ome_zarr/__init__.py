"""OME-Zarr (OME-NGFF) pyramids: :mod:`.read` (levels, regions, a cache of decoded chunks) and :mod:`.write`
(:func:`write_ome_zarr`, ``lfnet-convert``). Neither imports zarr until it reads or writes one.
"""

from lfnet.io.ome_zarr.read import (
    SUPPORTED_DTYPES,
    ChunkCache,
    Level,
    Pyramid,
    describe,
    is_ome_zarr,
    is_zarr_folder,
    open_pyramid,
    parse_bytes,
)
from lfnet.io.ome_zarr.write import write_ome_zarr

__all__ = [
    "SUPPORTED_DTYPES",
    "ChunkCache",
    "Level",
    "Pyramid",
    "describe",
    "is_ome_zarr",
    "is_zarr_folder",
    "open_pyramid",
    "parse_bytes",
    "write_ome_zarr",
]
