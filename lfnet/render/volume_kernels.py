"""Compiled passes over a compact volume's uint16 levels (:mod:`lfnet.io.store`): what :mod:`lfnet.render.prepare`
builds from the voxels without a float copy of them."""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["level_brick_ranges"]


@numba.njit(parallel=True, cache=True)
def _brick_minmax(q, brick, rz, ry, rx, nbz, nby, nbx, lo, hi):
    D, H, W = q.shape
    for bz in numba.prange(nbz):
        z0, z1 = max(bz * brick - rz, 0), min((bz + 1) * brick + rz, D - 1)
        for by in range(nby):
            y0, y1 = max(by * brick - ry, 0), min((by + 1) * brick + ry, H - 1)
            for bx in range(nbx):
                x0, x1 = max(bx * brick - rx, 0), min((bx + 1) * brick + rx, W - 1)
                mn = q[z0, y0, x0]
                mx = mn
                for z in range(z0, z1 + 1):
                    for y in range(y0, y1 + 1):
                        for x in range(x0, x1 + 1):
                            v = q[z, y, x]
                            mn = min(mn, v)
                            mx = max(mx, v)
                lo[bz, by, bx] = mn
                hi[bz, by, bx] = mx


def level_brick_ranges(q: np.ndarray, scale: float, brick: int, reach: tuple[int, int, int] = (0, 0, 0)):
    """:func:`lfnet.render.prepare.brick_ranges` of the intensities ``q · scale`` (the same footprints: brick ``b``
    reads voxels ``b·brick − r … (b+1)·brick + r``, clamped to the grid as edge replication does), in one parallel
    pass over the levels, as float32 intensities.

    >>> q = np.arange(27, dtype=np.uint16).reshape(3, 3, 3)
    >>> lo, hi = level_brick_ranges(q, 0.5, 2)
    >>> lo.shape, float(lo[0, 0, 0]), float(hi[0, 0, 0])
    ((1, 1, 1), 0.0, 13.0)
    """
    D, H, W = q.shape
    nb = [max(1, -(-(n - 1) // brick)) for n in (D, H, W)]
    lo = np.empty(nb, q.dtype)
    hi = np.empty(nb, q.dtype)
    _brick_minmax(q, int(brick), int(reach[0]), int(reach[1]), int(reach[2]), *nb, lo, hi)
    return (lo * float(scale)).astype(np.float32), (hi * float(scale)).astype(np.float32)  # (float64 products)
