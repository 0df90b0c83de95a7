"""Compiled primitives shared by the numba marcher and its shading: trilinear reads, ray points in voxel
coordinates, bilinear table reads, ray/box clipping and the depth of an opacity crossing (inlined into the marching
loop)."""

from __future__ import annotations

import math

import numba

__all__ = ["bilerp2", "bilerp_channel", "crossing", "cube_exit", "slab", "trilinear", "voxel"]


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


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def slab(o, d, lo, hi, t0, t1):
    """Intersect [t0, t1] with the ray's passage through the slab lo ≤ o + t·d ≤ hi."""
    if abs(d) < 1e-15:
        if o < lo or o > hi:
            return 1.0, 0.0
        return t0, t1
    a = (lo - o) / d
    b = (hi - o) / d
    if a > b:
        a, b = b, a
    return max(t0, a), min(t1, b)


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def cube_exit(ox, oy, oz, dx, dy, dz, idx, idy, idz, bx, by, bz, lk, bw, box_min):
    """Distance along the ray to where it leaves the cube of bricks within ``lk − 1`` of brick (bx, by, bz)."""
    t_exit = math.inf
    if dx > 1e-15:
        t_exit = min(t_exit, ((bx + lk) * bw[0] + box_min[0] - ox) * idx)
    elif dx < -1e-15:
        t_exit = min(t_exit, ((bx - lk + 1) * bw[0] + box_min[0] - ox) * idx)
    if dy > 1e-15:
        t_exit = min(t_exit, ((by + lk) * bw[1] + box_min[1] - oy) * idy)
    elif dy < -1e-15:
        t_exit = min(t_exit, ((by - lk + 1) * bw[1] + box_min[1] - oy) * idy)
    if dz > 1e-15:
        t_exit = min(t_exit, ((bz + lk) * bw[2] + box_min[2] - oz) * idz)
    elif dz < -1e-15:
        t_exit = min(t_exit, ((bz - lk + 1) * bw[2] + box_min[2] - oz) * idz)
    return t_exit


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def bilerp_channel(table, i0, j0, fi, fj, ch):
    """Channel ``ch`` of ``table [N, N, C]`` between nodes ``(i0, j0)`` and ``(i0 + 1, j0 + 1)``."""
    lo = table[i0, j0, ch] * (1.0 - fj) + table[i0, j0 + 1, ch] * fj
    hi = table[i0 + 1, j0, ch] * (1.0 - fj) + table[i0 + 1, j0 + 1, ch] * fj
    return lo * (1.0 - fi) + hi * fi


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def crossing(t, step, zpt, level, acc_before, w, t_lo, t_hi):
    """Eye depth where the accumulated opacity reaches ``level`` inside the slab ``[t − Δs/2, t + Δs/2]``,
    linearly interpolated between its front and back opacities (and kept inside the ray's ``[t_lo, t_hi]``)."""
    frac = min(max((level - acc_before) / w, 0.0), 1.0)
    return min(max(t + (frac - 0.5) * step, t_lo), t_hi) * zpt
