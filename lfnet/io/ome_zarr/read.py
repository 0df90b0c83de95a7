"""OME-Zarr (OME-NGFF) pyramids in (issue #37), through zarr-python 3; :mod:`lfnet.io.ome_zarr.write` writes them.

**In** (:func:`open_pyramid`): an OME-NGFF 0.4 (Zarr v2) or 0.5 (Zarr v3) image folder. Its ``multiscales`` datasets
are read through their ``path`` s, whatever the writer named them (ome-zarr-py: ``s0``…, ngff-zarr: ``scale0/image``
…), with their ``scale`` / ``translation`` transforms (and the multiscale's own, applied after them): anisotropic
spacing, levels halved along some axes only, non-integer factors (181 → 90 voxels: the scale says 2.011). The
spatial axes ``z, y, x`` are lfnet's world ``z, y, x`` (as for ``.npy``, DESIGN §8); a 4-D or 5-D image gives its
first time point and channel (:attr:`Pyramid.notes` says so). Levels are read chunk-aligned through a cache of
decoded chunks (:class:`ChunkCache`, bounded in bytes), so a region read twice is decoded once.

Every refusal is one line: a folder that is not OME-Zarr, a missing level, a non-monotone pyramid, an unsupported
data type or codec.
"""

from __future__ import annotations

import itertools
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "SPATIAL_AXES",
    "SUPPORTED_DTYPES",
    "ChunkCache",
    "Level",
    "Pyramid",
    "describe",
    "is_ome_zarr",
    "is_zarr_folder",
    "open_pyramid",
    "parse_bytes",
]

#: the voxel types read (anything else is refused in one line)
SUPPORTED_DTYPES = ("uint8", "int8", "uint16", "int16", "float32", "float64")
#: the spatial axes, in lfnet's world order (a file may list them in another)
SPATIAL_AXES = ("z", "y", "x")


def is_zarr_folder(path: Path) -> bool:
    """Whether ``path`` is a folder with Zarr metadata (v3 ``zarr.json`` or v2 ``.zgroup`` / ``.zattrs``)."""
    path = Path(path)
    return path.is_dir() and any((path / f).is_file() for f in ("zarr.json", ".zgroup", ".zattrs"))


def is_ome_zarr(path: Path) -> bool:
    """Whether ``path`` is a Zarr folder, or a folder named ``*.zarr`` (then read as one, to refuse it in one line
    when it is not an OME-Zarr image)."""
    path = Path(path)
    return is_zarr_folder(path) or (path.is_dir() and path.name.lower().endswith(".zarr"))


def parse_bytes(value) -> int | None:
    """``volume.memory_budget``: bytes as a number or a string with a unit (``"2GB"``, ``"512 MiB"``); ``None``: none.

    >>> parse_bytes("2GB"), parse_bytes("1.5 GiB"), parse_bytes(4096), parse_bytes(None)
    (2000000000, 1610612736, 4096, None)
    """
    if value is None or (isinstance(value, str) and value.strip().lower() in ("", "none", "null", "auto")):
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        n = float(value)
    else:
        text = str(value).strip().replace(" ", "")
        units = {"": 1, "b": 1, "kb": 1e3, "mb": 1e6, "gb": 1e9, "tb": 1e12, "kib": 2**10, "mib": 2**20,
                 "gib": 2**30, "tib": 2**40, "k": 1e3, "m": 1e6, "g": 1e9, "t": 1e12}  # fmt: skip
        i = len(text)
        while i > 0 and text[i - 1].isalpha():
            i -= 1
        try:
            n = float(text[:i]) * units[text[i:].lower()]
        except (ValueError, KeyError):
            n = float("nan")
    if not math.isfinite(n) or n <= 0:
        raise ValueError(f"volume.memory_budget must be a positive number of bytes or a size like 2GB; got {value!r}")
    return int(n)


class ChunkCache:
    """Decoded chunks, least recently used first out, at most ``limit`` bytes; counts ``hits`` and ``bytes_read``
    (the decoded bytes read from the store)."""

    def __init__(self, limit: int) -> None:
        self.limit = int(limit)
        self.used = 0
        self.hits = 0
        self.misses = 0
        self.bytes_read = 0
        self._items: OrderedDict = OrderedDict()

    def get(self, key, load):
        if key in self._items:
            self._items.move_to_end(key)
            self.hits += 1
            return self._items[key]
        value = load()
        self.misses += 1
        self.bytes_read += value.nbytes
        if value.nbytes <= self.limit:
            self._items[key] = value
            self.used += value.nbytes
            while self.used > self.limit and self._items:
                _, old = self._items.popitem(last=False)
                self.used -= old.nbytes
        return value


@dataclass
class Level:
    """One level of a pyramid.

    Attributes:
        index: 0 for the finest.
        path: the dataset's path inside the image folder.
        shape: ``(D, H, W)`` spatial voxels.
        spacing: ``(sz, sy, sx)`` physical voxel size (its ``scale``).
        origin: ``(z, y, x)`` physical position of voxel ``(0, 0, 0)``'s centre (its ``translation``).
        dtype: the stored voxel type.
        chunks: ``(cz, cy, cx)`` the array's (inner) chunk shape.
    """

    index: int
    path: str
    shape: tuple[int, int, int]
    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]
    dtype: np.dtype
    chunks: tuple[int, int, int]
    array: object = field(repr=False, default=None)

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape)) * self.dtype.itemsize


@dataclass
class Pyramid:
    """An OME-Zarr image's levels (:func:`open_pyramid`), finest first.

    Attributes:
        path: the image folder.
        version: ``"0.4"`` or ``"0.5"``.
        levels: the :class:`Level` s, finest first.
        select: the index of each non-spatial axis read (``0``: the first time point and channel), by axis name.
        notes: what was left out (other time points and channels), for the user.
        cache: the decoded chunks (:class:`ChunkCache`).
    """

    path: Path
    version: str
    levels: list[Level]
    axes: list[str]
    select: dict
    notes: list[str]
    cache: ChunkCache = field(default_factory=lambda: ChunkCache(512 << 20))

    def read(self, level: int, region=None) -> np.ndarray:
        """Voxels ``[z0:z1, y0:y1, x0:x1]`` (``region``, default all) of ``level`` as a ``[D, H, W]`` array in the
        file's type, read chunk by chunk through :attr:`cache`."""
        lv = self.levels[level]
        region = [(0, n) for n in lv.shape] if region is None else [(int(a), int(b)) for a, b in region]
        nbytes = int(np.prod([b - a for a, b in region])) * lv.dtype.itemsize
        if nbytes > self.cache.limit // 4:  # a large read would churn the cache (and double its memory): one call,
            # which zarr decodes chunk by chunk on its own threads (3x faster than a call a chunk), nothing kept
            self.cache.misses += 1
            self.cache.bytes_read += int(np.prod([min(n, -(-b // c) * c) - a // c * c for (a, b), c, n in
                                                  zip(region, lv.chunks, lv.shape)])) * lv.dtype.itemsize  # fmt: skip
            return self._block(lv, [slice(a, b) for a, b in region])
        out = np.empty(tuple(b - a for a, b in region), lv.dtype)
        ranges = [range(a // c, -(-b // c)) for (a, b), c in zip(region, lv.chunks)]
        for iz in ranges[0]:
            for iy in ranges[1]:
                for ix in ranges[2]:
                    idx = (iz, iy, ix)
                    block = self.cache.get((level, idx), lambda idx=idx: self._chunk(lv, idx))
                    lo = [i * c for i, c in zip(idx, lv.chunks)]
                    src, dst = [], []
                    for (a, b), c0, n in zip(region, lo, block.shape):
                        s0, s1 = max(a, c0), min(b, c0 + n)
                        src.append(slice(s0 - c0, s1 - c0))
                        dst.append(slice(s0 - a, s1 - a))
                    out[tuple(dst)] = block[tuple(src)]
        return out

    def _chunk(self, lv: Level, idx) -> np.ndarray:
        return self._block(lv, [slice(i * c, min((i + 1) * c, n)) for i, c, n in zip(idx, lv.chunks, lv.shape)],
                           f"chunk {idx}")  # fmt: skip

    def _block(self, lv: Level, sl: list[slice], what: str = "") -> np.ndarray:
        """Voxels ``sl`` (slices along ``z, y, x``, whatever the file's axis order) of ``lv`` as ``[z, y, x]``."""
        names = [a for a in self.axes if a in SPATIAL_AXES]
        sl = [sl[SPATIAL_AXES.index(a)] for a in names]  # z, y, x → the file's order
        key = []
        spatial = iter(sl)
        for name in self.axes:
            key.append(next(spatial) if name in SPATIAL_AXES else self.select[name])
        try:
            block = np.asarray(lv.array[tuple(key)])
        except Exception as exc:  # a codec that cannot decode, a missing or truncated chunk file
            raise ValueError(f"{self.path}/{lv.path}: cannot read {what or 'the region'}: {type(exc).__name__}: "
                             f"{exc}") from exc  # fmt: skip
        return self._to_zyx(block)

    def _to_zyx(self, block: np.ndarray) -> np.ndarray:
        names = [a for a in self.axes if a in SPATIAL_AXES]
        return np.transpose(block, [names.index(a) for a in SPATIAL_AXES]) if names != list(SPATIAL_AXES) else block

    def physical_box(self, level: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``(first, last)`` voxel centres of ``level`` in physical ``(z, y, x)``."""
        lv = self.levels[level]
        o, s = np.asarray(lv.origin), np.asarray(lv.spacing)
        return o, o + (np.asarray(lv.shape) - 1) * s


def _transforms(items, where: str) -> tuple[np.ndarray | None, np.ndarray | None]:
    scale = translation = None
    for t in items or []:
        kind = t.get("type")
        if kind == "scale":
            scale = np.asarray(t.get("scale"), np.float64)
        elif kind == "translation":
            translation = np.asarray(t.get("translation"), np.float64)
        elif kind == "identity":
            continue
        else:
            raise ValueError(f"{where}: coordinate transformation {kind!r} is not supported (scale, translation only)")
    return scale, translation


def open_pyramid(path, cache_bytes: int = 512 << 20) -> Pyramid:
    """The levels of the OME-Zarr image at ``path`` (nothing is read but metadata).

    Raises:
        ValueError: in one line, for a folder that is not an OME-Zarr image (no ``multiscales``), a level whose array
            is missing or cannot be opened (an unknown codec), fewer than three spatial axes, a non-monotone pyramid
            (a level finer or larger than the one before), or an unsupported data type.
    """
    import zarr

    path = Path(path)
    try:
        group = zarr.open_group(str(path), mode="r")
        attrs = group.attrs.asdict()
    except Exception as exc:
        raise ValueError(f"{path}: not an OME-Zarr image (cannot open it as a Zarr group: {exc})") from exc
    ome = attrs.get("ome") if isinstance(attrs.get("ome"), dict) else attrs
    multiscales = ome.get("multiscales")
    if not multiscales:
        raise ValueError(f"{path}: not an OME-Zarr image (its Zarr attributes have no 'multiscales')")
    ms = multiscales[0]
    version = str(ome.get("version") or ms.get("version") or ("0.5" if "ome" in attrs else "0.4"))
    axes = [(a.get("name") if isinstance(a, dict) else str(a)).lower() for a in ms.get("axes", [])]
    datasets = ms.get("datasets") or []
    if not datasets:
        raise ValueError(f"{path}: the OME-Zarr multiscales lists no datasets (levels)")
    if not axes:  # (0.3 and older: zyx implied for 3-D)
        axes = ["t", "c", "z", "y", "x"][-len(_open_level(group, path, datasets[0]["path"]).shape) :]
    if sorted(a for a in axes if a in SPATIAL_AXES) != sorted(SPATIAL_AXES):
        raise ValueError(f"{path}: expected the spatial axes z, y, x; the image's axes are {axes}")
    g_scale, g_trans = _transforms(ms.get("coordinateTransformations"), str(path))
    spatial = [i for i, a in enumerate(axes) if a in SPATIAL_AXES]
    order = [axes[i] for i in spatial]
    perm = [order.index(a) for a in SPATIAL_AXES]  # file's spatial order -> z, y, x
    levels: list[Level] = []
    for k, ds in enumerate(datasets):
        where = f"{path}/{ds.get('path')}"
        arr = _open_level(group, path, ds.get("path"))
        if arr.ndim != len(axes):
            raise ValueError(f"{where}: the array has {arr.ndim} axes, the multiscales names {len(axes)} ({axes})")
        dtype = np.dtype(str(arr.dtype)) if not isinstance(arr.dtype, np.dtype) else arr.dtype
        if dtype.name not in SUPPORTED_DTYPES:
            raise ValueError(f"{where}: voxel type {dtype} is not supported; supported: {', '.join(SUPPORTED_DTYPES)}")
        scale, trans = _transforms(ds.get("coordinateTransformations"), where)
        scale = np.ones(len(axes)) if scale is None else scale
        trans = np.zeros(len(axes)) if trans is None else trans
        if g_scale is not None:
            scale, trans = scale * g_scale, trans * g_scale
        if g_trans is not None:
            trans = trans + g_trans
        if len(scale) != len(axes) or len(trans) != len(axes):
            raise ValueError(f"{where}: its scale/translation have {len(scale)}/{len(trans)} entries for {axes}")
        sp = tuple(float(scale[spatial[p]]) for p in perm)
        if not all(math.isfinite(s) and s > 0 for s in sp):
            raise ValueError(f"{where}: its scale {list(scale)} is not positive")
        shape = tuple(int(arr.shape[spatial[p]]) for p in perm)
        chunks = tuple(int(arr.chunks[spatial[p]]) for p in perm)
        levels.append(Level(k, str(ds.get("path")), shape, sp, tuple(float(trans[spatial[p]]) for p in perm),
                            dtype, chunks, arr))  # fmt: skip
    for a, b in itertools.pairwise(levels):
        coarser = all(nb <= na for na, nb in zip(a.shape, b.shape))
        if not coarser or any(sb < sa * (1 - 1e-9) for sa, sb in zip(a.spacing, b.spacing)):
            raise ValueError(f"{path}: the pyramid is not monotone: level {b.index} ({b.path}, {b.shape}, spacing "
                             f"{b.spacing}) is finer than level {a.index} ({a.path}, {a.shape}, "
                             f"spacing {a.spacing})")  # fmt: skip
    select, notes = {}, []
    for a, n in zip(axes, levels[0].array.shape):
        if a not in SPATIAL_AXES:
            select[a] = 0
            if n > 1:
                kind = {"t": "time point", "c": "channel"}.get(a, f"index along axis {a!r}")
                notes.append(f"read the first {kind} of {n} ({path.name})")
    return Pyramid(path, version, levels, axes, select, notes, ChunkCache(cache_bytes))


def _open_level(group, path: Path, name):
    if not name:
        raise ValueError(f"{path}: a multiscales dataset has no path")
    try:
        return group[str(name)]
    except KeyError as exc:
        raise ValueError(f"{path}: level {name!r} is listed in the multiscales but missing from the folder") from exc
    except Exception as exc:  # an unknown codec or broken array metadata
        raise ValueError(f"{path}/{name}: cannot open the level: {type(exc).__name__}: {exc}") from exc


def describe(pyr: Pyramid) -> str:
    """One line per level, for messages."""
    return "; ".join(f"{lv.index}: {'×'.join(map(str, lv.shape))} ({lv.path})" for lv in pyr.levels)
