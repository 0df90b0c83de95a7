"""OME-Zarr (OME-NGFF) pyramids out (issue #37), through zarr-python 3; :mod:`lfnet.io.ome_zarr.read` reads them.

**Out** (:func:`write_ome_zarr`): OME-NGFF 0.5, Zarr v3 sharded arrays (64³ chunks in shards of 1 × 4 × 4 chunks,
zstd), levels of 2× block means until the coarsest fits in 64³ voxels, written slab by slab (each slab, a multiple
of ``2^L`` planes and of a shard's depth, feeds every level: memory stays a few slabs whatever the size), into a
temporary folder renamed into place at the end (nothing half-written on error).

Every refusal is one line: an existing ``out`` without ``overwrite``, a volume that is not 3-D (a voxel type the
reader does not take is written as float32).
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from lfnet.io.ome_zarr.read import SPATIAL_AXES, SUPPORTED_DTYPES, ChunkCache, Pyramid, is_ome_zarr, open_pyramid
from lfnet.io.store import release_pages

__all__ = ["write_ome_zarr"]


def _level_shapes(shape, min_side: int = 64) -> list[tuple[int, int, int]]:
    shapes = [tuple(int(n) for n in shape)]
    while max(shapes[-1]) > min_side and min(shapes[-1]) >= 4:
        shapes.append(tuple(n // 2 for n in shapes[-1]))
    return shapes


def write_ome_zarr(volume_or_path, out, *, overwrite: bool = False, chunk: int = 64, shard_chunks: int = 4,
                   progress: bool | None = None, slab_bytes: int = 64 << 20) -> Path:  # fmt: skip
    """Write an OME-NGFF 0.5 pyramid (see the module docstring) of a volume, streaming slab by slab.

    Args:
        volume_or_path: a file any of lfnet's readers read (:func:`lfnet.io.readers.read_raw`: its raw intensities,
            HU stay HU, in world orientation, with its spacing), a :class:`~lfnet.volume.Volume` (the file it was
            read from when it has one, else its [0, 1] intensities as float32) or a ``[D, H, W]`` array (or anything
            sliced along ``z`` with ``shape``, ``ndim`` and ``dtype``: a zarr or h5py array, read slab by slab).
        out: the ``.ome.zarr`` folder to write.
        overwrite: replace an existing ``out`` (else refused).
        chunk: the chunk edge (voxels); shards hold one chunk along z and up to ``shard_chunks²`` across.
        progress: a progress bar on stderr (default: when stderr is a terminal).

    Returns:
        ``out``.

    Raises:
        FileExistsError: ``out`` exists and ``overwrite`` is false.
        ValueError: an unreadable source (one line); nothing is left at ``out`` (nor a temporary folder).
    """
    import zarr
    from zarr.codecs import ZstdCodec

    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists: choose another folder or pass overwrite=true")
    raw, spacing, name = _source(volume_or_path)
    if raw.ndim != 3 or min(raw.shape) < 2:
        raise ValueError(f"a volume to convert must be 3-D with 2 voxels an axis; got shape {raw.shape}")
    dtype = np.dtype(raw.dtype)
    if dtype.name not in SUPPORTED_DTYPES:
        dtype = np.dtype(np.float32)
    shapes = _level_shapes(raw.shape, chunk)
    L = len(shapes) - 1
    tmp = out.with_name(f".{out.name}.partial-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=3)
        arrays = []
        for k, shp in enumerate(shapes):
            ch = tuple(min(chunk, n) for n in shp)
            # one chunk deep along z, shard_chunks² chunks across: a slab of whole chunk planes fills whole shards
            # (a deeper shard would be read, decoded and rewritten by every slab that reaches into it)
            sh = (ch[0], *(min(n, c * shard_chunks) for n, c in zip(shp[1:], ch[1:])))
            sh = tuple(-(-s // c) * c for s, c in zip(sh, ch))  # a whole number of chunks per shard
            arrays.append(root.create_array(f"s{k}", shape=shp, dtype=dtype, chunks=ch, shards=sh,
                                            compressors=ZstdCodec(level=3), dimension_names=list(SPATIAL_AXES),
                                            fill_value=0))  # fmt: skip
        _stream_levels(raw, dtype, shapes, arrays, slab_bytes, _progress(progress, raw.shape[0], out.name),
                       min(chunk, shapes[0][0]))  # fmt: skip
        sp = np.asarray(spacing, np.float64)
        datasets = []
        for k in range(L + 1):
            f = 2.0**k
            datasets.append({"path": f"s{k}", "coordinateTransformations": [
                {"type": "scale", "scale": [float(v) for v in sp * f]},
                {"type": "translation", "translation": [float(v) for v in sp * (f - 1) / 2]}]})  # fmt: skip
        root.attrs["ome"] = {"version": "0.5", "multiscales": [{
            "name": name, "axes": [{"name": a, "type": "space"} for a in SPATIAL_AXES], "datasets": datasets,
            "type": "mean", "metadata": {"method": "lfnet.io.write_ome_zarr, 2x2x2 means"}}]}  # fmt: skip
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _source(volume_or_path):
    """(raw [D, H, W] array, spacing, name) of what :func:`write_ome_zarr` converts."""
    if isinstance(volume_or_path, (str, os.PathLike)):
        from lfnet.io.readers import read_raw

        path = Path(volume_or_path)
        if is_ome_zarr(path):
            pyr = open_pyramid(path)
            return _PyramidSource(pyr), pyr.levels[0].spacing, path.name
        raw = read_raw(path)
        data = raw.data if raw.keep is None else np.where(raw.keep, raw.data, raw.data.min())
        return data, raw.spacing, path.name
    if isinstance(volume_or_path, np.ndarray) or (hasattr(volume_or_path, "__getitem__") and hasattr(
            volume_or_path, "shape") and not hasattr(volume_or_path, "spacing")):  # fmt: skip
        return volume_or_path, (1.0, 1.0, 1.0), "array"
    meta = getattr(volume_or_path, "meta", None)
    if isinstance(meta, dict) and meta.get("path") and Path(meta["path"]).exists():  # the file's own intensities
        return _source(meta["path"])
    store = getattr(volume_or_path, "store", None)
    if store is not None:
        return _StoreFloats(store), tuple(volume_or_path.spacing), getattr(volume_or_path, "name", "")
    data = volume_or_path.data.detach().cpu().numpy()
    return data, tuple(volume_or_path.spacing), getattr(volume_or_path, "name", "")


class _StoreFloats:
    """A compact volume's store as a sliceable float32 source (slab by slab: no full-size copy)."""

    def __init__(self, store) -> None:
        self.store, self.shape, self.ndim, self.dtype = store, store.shape, 3, np.dtype(np.float32)

    def __getitem__(self, key):
        z = key[0] if isinstance(key, tuple) else key
        return self.store.floats(z.start, z.stop)


class _PyramidSource:
    """Level 0 of an OME-Zarr pyramid as a sliceable source (slabs read through its chunks)."""

    def __init__(self, pyr: Pyramid) -> None:
        lv = pyr.levels[0]
        self.pyr, self.shape, self.ndim, self.dtype = pyr, lv.shape, 3, lv.dtype
        pyr.cache = ChunkCache(0)  # (each chunk is read once, in order)

    def __getitem__(self, key):
        z = key[0] if isinstance(key, tuple) else key
        return self.pyr.read(0, [(z.start, min(z.stop, self.shape[0])), (0, self.shape[1]), (0, self.shape[2])])


def _stream_levels(raw, dtype, shapes, arrays, slab_bytes: int, tick, depth: int = 1) -> None:
    """Level 0 slab by slab; each coarser level from the 2×2×2 means of the one below, a slab at a time (``2^L``
    planes of level 0 make one plane of level ``L``; a slab is also a whole number of level 0's ``depth``-plane
    shards): every array is written in order, level 0's shards once each."""
    L = len(shapes) - 1
    unit = math.lcm(2**L, int(depth))
    plane = int(np.prod(raw.shape[1:])) * max(4, np.dtype(raw.dtype).itemsize)
    step = max(unit, (max(1, slab_bytes // plane) // unit) * unit)
    D = raw.shape[0]
    carry: list[np.ndarray | None] = [None] * (L + 1)  # planes of each level waiting for a partner plane
    written = [0] * (L + 1)
    for z0 in range(0, D, step):
        z1 = min(D, z0 + step)
        slab = np.array(raw[z0:z1])  # a copy: a memory map's pages are released below
        release_pages(raw)  # read pages of a mapped .npy would otherwise stay resident: the whole file at the end
        _put(arrays[0], written, 0, _cast(slab, dtype))
        tick(z1 - z0)
        # 16-bit integers: the first means in float32 (a sum of 8 is exact), half the memory of the largest slab
        small_int = slab.dtype.kind in "iu" and slab.dtype.itemsize <= 2
        cur = slab.astype(np.float32 if small_int else np.float64)
        for k in range(1, L + 1):
            if carry[k] is not None:
                cur = np.concatenate([carry[k], cur], axis=0)
                carry[k] = None
            n = cur.shape[0] // 2
            if cur.shape[0] % 2:
                carry[k] = cur[-1:]
            if n == 0:
                break
            h, w = shapes[k][1], shapes[k][2]
            block = _mean2(cur, n, h, w)
            n = min(n, shapes[k][0] - written[k])
            if n <= 0:
                break
            _put(arrays[k], written, k, _cast(block[:n], dtype))
            cur = block[:n]
    tick(None)


def _mean2(cur: np.ndarray, n: int, h: int, w: int) -> np.ndarray:
    """The means of the ``n × h × w`` whole 2×2×2 blocks of ``cur`` as float64, by pairwise sums along each axis (a
    reduction over three strided axes is 5× slower); float32 input (16-bit integers) sums exactly."""
    b = cur[0 : 2 * n : 2] + cur[1 : 2 * n : 2]
    b = b[:, 0 : 2 * h : 2] + b[:, 1 : 2 * h : 2]
    b = b[:, :, 0 : 2 * w : 2].astype(np.float64) + b[:, :, 1 : 2 * w : 2]
    b *= 0.125
    return b


def _put(array, written: list[int], k: int, data: np.ndarray) -> None:
    z = written[k]
    array[z : z + data.shape[0]] = data
    written[k] = z + data.shape[0]


def _cast(data: np.ndarray, dtype: np.dtype) -> np.ndarray:
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        data = np.clip(np.rint(data), info.min, info.max) if data.dtype.kind == "f" else data
    return data.astype(dtype, copy=False)


def _progress(enabled: bool | None, total: int, label: str):
    """A callable ``tick(planes)`` drawing a one-line bar on stderr (``tick(None)`` ends it)."""
    enabled = sys.stderr.isatty() if enabled is None else bool(enabled)
    done = [0]
    t0 = time.perf_counter()

    def tick(n):
        if not enabled:
            return
        if n is None:
            sys.stderr.write("\n")
            sys.stderr.flush()
            return
        done[0] += n
        frac = done[0] / max(1, total)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\rwriting {label}: [{bar:<30}] {100 * frac:5.1f} % ({done[0]}/{total} planes, "
                         f"{time.perf_counter() - t0:.1f} s)")  # fmt: skip
        sys.stderr.flush()

    return tick
