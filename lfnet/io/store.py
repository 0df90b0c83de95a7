"""A volume's voxels stored once, compactly: 16-bit levels of the normalised intensity (issue #31).

A clinical CT is int16 on disk; lfnet used to hold it as float32 intensities in [0, 1] (twice the file) built through
full-size float64 temporaries (eight times). :class:`VolumeStore` keeps ``uint16`` levels ``q`` with one scale,
``t = q · scale``, built from the raw (possibly memory-mapped) array slab by slab, so no full-size temporary exists:

- **exact** when the mapping is a window of integer raw values whose width fits 16 bits (the CT window
  [−1024, 3071] HU of an integer file): ``q = clip(raw, low, high) − low`` and ``scale = 1 / (high − low)``, the same
  intensities as the float32 mapping (to float32 rounding);
- otherwise ``q = round(t · 65535)``: a level is 1/16 of an entry of the 4096-entry TF table, finer than anything
  the TF can show (measured in ``docs/benchmarks.md``).

The marchers interpolate ``q`` and multiply by ``scale`` (interpolation is linear, so that is the interpolation of
``t``). The same pass counts every level (:attr:`VolumeStore.counts`), from which the histograms of ``tf.png`` and the
TF editor and the value range come without touching the voxels again.
"""

from __future__ import annotations

import math
import mmap
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["LEVELS", "SLAB_BYTES", "VolumeStore", "build_store", "integer_percentiles"]

#: levels of a generic (inexact) store: ``t = q / LEVELS``
LEVELS = 65535
#: raw bytes converted per slab (bounds every temporary of the conversion)
SLAB_BYTES = 32 << 20


@dataclass(eq=False)
class VolumeStore:
    """Attributes:
    q: ``[D, H, W]`` uint16 levels, C-contiguous.
    scale: the intensity of one level (``t = q · scale``, in [0, 1]).
    exact: whether ``q · scale`` is exactly the float mapping's intensity (an integer window).
    counts: ``[65536]`` int64 voxels per level.
    """

    q: np.ndarray
    scale: float
    exact: bool
    counts: np.ndarray

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(s) for s in self.q.shape)  # type: ignore[return-value]

    @property
    def nbytes(self) -> int:
        return int(self.q.nbytes)

    def _level_floats(self, levels: np.ndarray) -> np.ndarray:
        """The float32 intensity of each level, as :meth:`floats` computes it."""
        if self.exact:
            return (levels.astype(np.float64) / round(1.0 / self.scale)).astype(np.float32)
        return (levels * np.float32(self.scale)).astype(np.float32)

    def value_range(self) -> tuple[float, float]:
        """The smallest and largest intensity (of :meth:`floats`), from the level counts."""
        t = self._level_floats(np.flatnonzero(self.counts)[[0, -1]])
        return float(t[0]), float(t[1])

    def histogram(self, bins: int) -> np.ndarray:
        """Voxels per bin of ``bins`` equal bins of [0, 1], as ``np.histogram`` of the float intensities counts them."""
        levels = np.flatnonzero(self.counts)
        t = self._level_floats(levels)
        counts, _ = np.histogram(t, bins=bins, range=(0.0, 1.0), weights=self.counts[levels])
        return counts.astype(np.int64)

    def floats(self, z0: int = 0, z1: int | None = None) -> np.ndarray:
        """Slabs ``z0:z1`` as float32 intensities (the exact division, as the float mapping computes them)."""
        return self._level_floats(self.q[z0:z1])


@numba.njit(parallel=True, cache=True)
def _window_levels(slab, lo, hi, out, counts):
    """``out = clip(slab, lo, hi) − lo`` (integers) and the count of every level, in parallel over chunks of planes
    (one row of ``counts [chunks, 65536]`` per chunk)."""
    n = slab.shape[0]
    chunks = counts.shape[0]
    for c in numba.prange(chunks):
        for z in range(c * n // chunks, (c + 1) * n // chunks):
            for y in range(slab.shape[1]):
                for x in range(slab.shape[2]):
                    v = min(max(np.int64(slab[z, y, x]), lo), hi) - lo
                    out[z, y, x] = v
                    counts[c, v] += 1


def _slab_planes(shape, itemsize: int) -> int:
    return max(1, SLAB_BYTES // max(1, int(np.prod(shape[1:])) * itemsize))


def release_pages(raw: np.ndarray) -> None:
    """Drop the pages of a memory-mapped array read so far (they would count towards the process's memory); a
    no-op for an array that is not mapped."""
    base = raw
    while base is not None and not isinstance(base, mmap.mmap):
        base = getattr(base, "_mmap", None) or getattr(base, "base", None)
    if isinstance(base, mmap.mmap) and hasattr(mmap, "MADV_DONTNEED"):
        try:
            base.madvise(mmap.MADV_DONTNEED)
        except (OSError, ValueError):
            pass


def _slowest_axis(raw: np.ndarray) -> int:
    return int(np.argmax([abs(st) if n > 1 else 0 for st, n in zip(raw.strides, raw.shape)]))


def _exact_window(raw: np.ndarray, low: float, high: float) -> bool:
    return (np.issubdtype(raw.dtype, np.integer) and float(low).is_integer() and float(high).is_integer()
            and 0 < high - low <= LEVELS)  # fmt: skip


def build_store(raw: np.ndarray, low: float, high: float, padding: np.ndarray | None = None,
                downsample: int = 1) -> VolumeStore:  # fmt: skip
    """The store of ``clip((raw − low) / (high − low), 0, 1)`` (``padding`` voxels → 0), built slab by slab.

    Args:
        raw: ``[D, H, W]`` raw values, any real dtype, any strides (a memory map is read once, its pages released).
        low, high: the window mapped to 0 and 1 (``high <= low``: all zeros, as the float mapping does).
        padding: optional boolean ``[D, H, W]``, ``True`` for padding voxels.
        downsample: ``f > 1`` stores the mean intensity of every ``f × f × f`` block (the voxels beyond the last
            whole block are dropped): ``f³`` times fewer voxels, the knob for a volume that does not fit.

    >>> raw = np.array([[[-2000, -1024, 0, 3071, 4000]]] * 2, np.int16).repeat(2, axis=1)
    >>> s = build_store(raw, -1024.0, 3071.0)
    >>> s.exact, s.q[0, 0].tolist(), s.value_range()
    (True, [0, 0, 1024, 4095, 4095], (0.0, 1.0))
    """
    f = int(downsample)
    if f < 1 or min(raw.shape) // f < 2:
        raise ValueError(f"volume.downsample={downsample} must be a positive integer leaving 2 voxels per axis of "
                         f"{tuple(raw.shape)}")  # fmt: skip
    q = np.empty(tuple(n // f for n in raw.shape), np.uint16)
    # slabs along the axis slowest in the file (largest stride): a reoriented memory map is then still read once,
    # front to back, whatever the axis order its header gave
    a = _slowest_axis(raw)
    raw, qv = np.moveaxis(raw, a, 0), np.moveaxis(q, a, 0)
    padding = None if padding is None else np.moveaxis(padding, a, 0)
    shape = qv.shape
    D = shape[0] * f
    counts = np.zeros(LEVELS + 1, np.int64)
    exact = f == 1 and _exact_window(raw, low, high)
    fast = exact and padding is None  # (padding is zeroed after the levels: those are counted afterwards)
    width = high - low
    step = max(1, _slab_planes(raw.shape, raw.dtype.itemsize) // f) * f
    for z0 in range(0, D, step):
        z1 = min(D, z0 + step)
        slab = np.asarray(raw[z0:z1, : shape[1] * f, : shape[2] * f])
        if f > 1:  # the block means of the mapped intensities (padding counted as 0)
            t = np.clip((slab.astype(np.float64) - low) / width, 0.0, 1.0) if width > 0 else np.zeros(slab.shape)
            if padding is not None:
                t[np.asarray(padding[z0:z1, : shape[1] * f, : shape[2] * f], dtype=bool)] = 0.0
            n = slab.shape[0] // f
            t = t.reshape(n, f, shape[1], f, shape[2], f).mean(axis=(1, 3, 5)).astype(np.float32)
            out = np.rint(t.astype(np.float64) * LEVELS).astype(np.uint16)
        elif width <= 0:
            out = np.zeros(slab.shape, np.uint16)
        elif fast:  # integer window: the levels are the raw values themselves, shifted (compiled: one pass)
            out = np.empty(slab.shape, np.uint16)
            part = np.zeros((max(1, min(numba.get_num_threads(), slab.shape[0])), LEVELS + 1), np.int64)
            _window_levels(np.ascontiguousarray(slab), int(low), int(high), out, part)
            counts += part.sum(axis=0)
        elif exact:
            out = (np.clip(slab.astype(np.int64), int(low), int(high)) - int(low)).astype(np.uint16)
        else:
            t = np.clip((slab.astype(np.float64) - low) / width, 0.0, 1.0).astype(np.float32)
            out = np.rint(t.astype(np.float64) * LEVELS).astype(np.uint16)
        if padding is not None and f == 1:
            out[np.asarray(padding[z0:z1], dtype=bool)] = 0
        qv[z0 // f : z1 // f] = out
        if not fast:
            counts += np.bincount(out.reshape(-1), minlength=LEVELS + 1)
        release_pages(raw)
    scale = 1.0 / (high - low) if exact else 1.0 / LEVELS
    return VolumeStore(q=q, scale=scale, exact=exact, counts=counts)


def integer_percentiles(raw: np.ndarray, percentiles: tuple[float, float], keep: np.ndarray | None = None):
    """``np.percentile(raw[keep], percentiles)`` (linear interpolation) of an integer array of at most 16-bit values,
    from one slab-wise count of every value: no full-size float copy. ``None`` for other dtypes or an empty array."""
    if not np.issubdtype(raw.dtype, np.integer) or raw.dtype.itemsize > 2:
        return None
    info = np.iinfo(raw.dtype)
    counts = np.zeros(int(info.max) - int(info.min) + 1, np.int64)
    a = _slowest_axis(raw)  # (as build_store reads it: each page once)
    raw, keep = np.moveaxis(raw, a, 0), None if keep is None else np.moveaxis(keep, a, 0)
    step = _slab_planes(raw.shape, raw.dtype.itemsize)
    for z0 in range(0, raw.shape[0], step):
        slab = np.asarray(raw[z0 : z0 + step])
        vals = slab if keep is None else slab[np.asarray(keep[z0 : z0 + step], dtype=bool)]
        counts += np.bincount((vals.reshape(-1).astype(np.int64) - int(info.min)), minlength=counts.size)
        release_pages(raw)
    n = int(counts.sum())
    if n == 0:
        return None
    cum = np.cumsum(counts)
    out = []
    for p in percentiles:
        qt = float(p) / 100.0
        h = n * qt + (1.0 - qt) - 1.0  # numpy's virtual index (method "linear"), rounded as numpy rounds it
        i = min(max(math.floor(h), 0), n - 1)
        g = h - math.floor(h)
        a = float(np.searchsorted(cum, i + 1) + int(info.min))  # the value of order statistic i (0-based)
        b = float(np.searchsorted(cum, min(i + 1, n - 1) + 1) + int(info.min))
        out.append(b - (b - a) * (1.0 - g) if g >= 0.5 else a + (b - a) * g)  # numpy's _lerp
    return out
