"""Compiled primitives shared by the numba marcher and its shading: trilinear reads, ray points in voxel
coordinates, bilinear table reads (inlined into the marching loop)."""

from __future__ import annotations

import numba

__all__ = ["bilerp2", "trilinear", "voxel"]


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def trilinear(vol, ux, uy, uz):
    D, H, W = vol.shape
    ix = min(int(ux), W - 2)
    iy = min(int(uy), H - 2)
    iz = min(int(uz), D - 2)
    fx = ux - ix
    fy = uy - iy
    fz = uz - iz
    c00 = vol[iz, iy, ix] * (1.0 - fx) + vol[iz, iy, ix + 1] * fx
    c01 = vol[iz, iy + 1, ix] * (1.0 - fx) + vol[iz, iy + 1, ix + 1] * fx
    c10 = vol[iz + 1, iy, ix] * (1.0 - fx) + vol[iz + 1, iy, ix + 1] * fx
    c11 = vol[iz + 1, iy + 1, ix] * (1.0 - fx) + vol[iz + 1, iy + 1, ix + 1] * fx
    c0 = c00 * (1.0 - fy) + c01 * fy
    c1 = c10 * (1.0 - fy) + c11 * fy
    return c0 * (1.0 - fz) + c1 * fz


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def voxel(ox, oy, oz, dx, dy, dz, t, box_min, vpw, W, H, D):
    """Voxel coordinates ``(x, y, z)`` of the ray point at ``t``, clamped to the grid."""
    x = min(max((ox + t * dx - box_min[0]) * vpw[0], 0.0), W - 1.0)
    y = min(max((oy + t * dy - box_min[1]) * vpw[1], 0.0), H - 1.0)
    z = min(max((oz + t * dz - box_min[2]) * vpw[2], 0.0), D - 1.0)
    return x, y, z


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def bilerp2(table, i0, j0, fi, fj):
    """``table [N, N]`` between nodes ``(i0, j0)`` and ``(i0 + 1, j0 + 1)``."""
    lo = table[i0, j0] * (1.0 - fj) + table[i0, j0 + 1] * fj
    hi = table[i0 + 1, j0] * (1.0 - fj) + table[i0 + 1, j0 + 1] * fj
    return lo * (1.0 - fi) + hi * fi
