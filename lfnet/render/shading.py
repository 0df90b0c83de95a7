"""Lighting of the marchers: where a sample or slab is shaded, and the Blinn-Phong term itself.

Where a slab is shaded (pre-integration, ``docs/conventions.md``):
    a slab that crosses a steep opacity edge absorbs, and so emits, nearly all its light at the crossing, not
    at its ends or its middle. Its shading point is the absorption-weighted mean position inside the slab,
    ``t* = t_f + u*·(t_b − t_f)`` with ``u*`` looked up in :func:`~lfnet.render.preintegration.preintegration_centroid`
    (the same linear-scalar model that gives the slab its colour and opacity); the gradient is read there.
    For a smooth, faint slab ``u* ≈ ½``, its sample, so smooth regions are shaded as before; the colour and
    opacity of every slab stay the pre-integrated ones (exact emission–absorption where the scalar is linear).
    Point sampling is shaded at its sample, as before.

On the surface (``Shading.surface_steps``): the scalar between two samples of trilinear data is not linear, so
    the linear model puts a crossing up to about a voxel from where the data really crosses (at a 2-voxel step),
    and the gradient there points elsewhere (the rings of a coarse step). The shading point is moved onto the
    data's own crossing of the value the model has there, ``s* = s_f + u*·(s_b − s_f)``, by regula falsi on the
    bracket ``[front, back]`` (``s* `` lies between the end values by construction): each step reads the scalar
    once and keeps the half-bracket that still brackets ``s*``. Slabs whose end values differ by at most
    :data:`SURFACE_MIN_DV` (smooth: nothing to locate) or whose opacity is below :data:`SURFACE_MIN_ALPHA` keep
    ``u*``.

The kernels here is compiled for the numba marcher (inlined into its loop); the torch marcher implements the
same formula on tensors (:func:`lfnet.render.torch_parts._shade`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import torch
import torch.nn.functional as F

from ._kernels import bilerp2, trilinear, voxel

__all__ = ["GRADIENTS", "blinn_phong", "gradient_at", "gradient_volume", "shading_fraction"]

#: Gradient estimators (``Shading.gradient``): ``central`` differences of the voxels (one-sided at the borders),
#: or ``sobel``: the same central difference smoothed by the binomial ``[1, 2, 1] / 4`` across the other two axes
#: (the 3×3×3 Sobel–Feldman operator; VTK's and Inviwo's smoother estimator), which averages the difference over
#: nine lines instead of one.
GRADIENTS = ("central", "sobel")

_FASTMATH = {"contract", "arcp", "nsz", "afn"}


def gradient_volume(data: torch.Tensor, voxel_world: tuple[float, float, float], kind: str = "central") -> np.ndarray:
    """The intensity gradient on the voxel grid, ``[3, D, H, W]`` float32, components ``(x, y, z)`` in world units.

    Args:
        data: ``[D, H, W]`` intensities.
        voxel_world: voxel size along ``(z, y, x)`` in world units.
        kind: one of :data:`GRADIENTS`.

    >>> ramp = torch.arange(4.0)[None, None, :].expand(4, 4, 4)  # rises along x by 1 per voxel
    >>> g = gradient_volume(ramp, (1.0, 1.0, 0.5), "sobel")
    >>> bool(np.allclose(g[0], 2.0) and np.allclose(g[1:], 0.0))
    True
    """
    if kind not in GRADIENTS:
        raise ValueError(f"gradient must be one of {GRADIENTS}; got {kind!r}")
    d = data.float()
    gz, gy, gx = torch.gradient(d, spacing=(voxel_world[0], voxel_world[1], voxel_world[2]))
    g = torch.stack([gx, gy, gz])
    del gx, gy, gz  # (the peak memory lfnet.stability.cost budgets: the volume, its gradient and these parts)
    if kind == "sobel":  # smooth each component across the two axes it does not differentiate (edge-replicated)
        w = torch.tensor([0.25, 0.5, 0.25])
        for comp, axes in ((0, (0, 1)), (1, (0, 2)), (2, (1, 2))):  # array axes (z, y, x) = (0, 1, 2)
            x = g[comp]
            for ax in axes:
                shape = [1, 1, 1]
                shape[ax] = 3
                pad = [0, 0, 0, 0, 0, 0]
                pad[2 * (2 - ax)] = pad[2 * (2 - ax) + 1] = 1
                x = F.conv3d(F.pad(x[None, None], pad, mode="replicate"), w.view(1, 1, *shape))[0, 0]
            g[comp] = x
    return g.contiguous().numpy()


#: End values closer than this: the slab is smooth and its shading point stays the model's centroid.
SURFACE_MIN_DV = 1e-3
#: Slabs fainter than this keep the model's centroid too: a surface is where the opacity crosses steeply, and a
#: faint slab's light is too little for its shading point to show (it saves the reads on wisps and faint layers).
SURFACE_MIN_ALPHA = 0.1


@numba.njit(cache=True, fastmath=_FASTMATH, error_model="numpy", inline="always")
def shading_fraction(cent, vol, vscale, val, vb, a, ox, oy, oz, dx, dy, dz, t_f, t_b, steps, box_min, vpw, W, H, D):
    """The shading point of the slab from ``t_f`` (value ``val``) to ``t_b`` (value ``vb``) of opacity ``a``, a
    fraction of the slab from its front (``vol · vscale``: the intensities):
    the centroid ``u*`` of the table ``cent [N, N]``, then (for a steep slab)
    ``steps`` regula-falsi steps onto the data's crossing of ``s*`` (module docstring)."""
    nc = cent.shape[0]
    xf = val * (nc - 1)
    i0 = min(max(int(xf), 0), nc - 2)
    xb = vb * (nc - 1)
    j0 = min(max(int(xb), 0), nc - 2)
    u = bilerp2(cent, i0, j0, xf - i0, xb - j0)
    if steps == 0 or abs(vb - val) <= SURFACE_MIN_DV or a < SURFACE_MIN_ALPHA:
        return u
    target = val + u * (vb - val)
    ua = 0.0
    sa = val - target
    ub = 1.0
    sb = vb - target
    for _ in range(steps):
        x, y, z = voxel(ox, oy, oz, dx, dy, dz, t_f + u * (t_b - t_f), box_min, vpw, W, H, D)
        sc = trilinear(vol, x, y, z) * vscale - target
        if (sc < 0.0) == (sa < 0.0):
            ua = u
            sa = sc
        else:
            ub = u
            sb = sc
        u = ua + sa / (sa - sb) * (ub - ua) if sa != sb else 0.5 * (ua + ub)
    return u


@numba.njit(cache=True, fastmath=_FASTMATH, error_model="numpy", inline="always")
def blinn_phong(sr, sg, sb, gx, gy, gz, dx, dy, dz, headlight, light, ka, kd, ks, shin):
    """Two-sided Blinn-Phong on colour ``(sr, sg, sb)`` with world gradient ``g`` (normal ``−g/|g|``) seen along
    the unit ray direction ``d``; the light is the headlight (``−d``) or the unit vector ``light`` towards it.
    A vanishing gradient (``|g| ≤ 1e-6``) leaves the colour unshaded. Each channel is clamped to 1."""
    gl = math.sqrt(gx * gx + gy * gy + gz * gz)
    if gl <= 1e-6:
        return sr, sg, sb
    nx, ny, nz = -gx / gl, -gy / gl, -gz / gl
    if headlight:
        lx, ly, lz = -dx, -dy, -dz
    else:
        lx, ly, lz = light[0], light[1], light[2]
    hx, hy, hz = lx - dx, ly - dy, lz - dz
    hl = math.sqrt(hx * hx + hy * hy + hz * hz)
    ndl = abs(nx * lx + ny * ly + nz * lz)
    ndh = abs(nx * hx + ny * hy + nz * hz) / hl if hl > 1e-12 else 1.0
    spec = ks * ndh**shin
    diff = ka + kd * ndl
    return min(sr * diff + spec, 1.0), min(sg * diff + spec, 1.0), min(sb * diff + spec, 1.0)


# ---------------------------------------------------------------------- gradients at the sample (compact volumes)
@numba.njit(cache=True, fastmath=_FASTMATH, error_model="numpy", inline="always")
def _diff(vol, z, y, x, comp, D, H, W):
    """``torch.gradient``'s difference of voxel ``(z, y, x)`` along ``comp`` (0: x, 1: y, 2: z), per voxel: central
    inside, one-sided at the two ends."""
    if comp == 0:
        a, b, n, i = max(x - 1, 0), min(x + 1, W - 1), W, x
        lo, hi = float(vol[z, y, a]), float(vol[z, y, b])
    elif comp == 1:
        a, b, n, i = max(y - 1, 0), min(y + 1, H - 1), H, y
        lo, hi = float(vol[z, a, x]), float(vol[z, b, x])
    else:
        a, b, n, i = max(z - 1, 0), min(z + 1, D - 1), D, z
        lo, hi = float(vol[a, y, x]), float(vol[b, y, x])
    return (hi - lo) * (0.5 if 0 < i < n - 1 else 1.0)


@numba.njit(cache=True, fastmath=_FASTMATH, error_model="numpy", inline="always")
def _component(vol, ix, iy, iz, fx, fy, fz, comp, sobel, D, H, W):
    """Component ``comp`` of the voxel gradient (:func:`gradient_volume`'s, per voxel) trilinearly read at
    ``(ix + fx, iy + fy, iz + fz)``: each of the 8 corners' difference, smoothed by ``[1, 2, 1] / 4`` across the
    two other axes (edge-replicated) for ``sobel``."""
    acc = 0.0
    r = 1 if sobel else 0
    for cz in range(2):
        wz = fz if cz else 1.0 - fz
        for cy in range(2):
            wy = fy if cy else 1.0 - fy
            for cx in range(2):
                w = wz * wy * (fx if cx else 1.0 - fx)
                z0, y0, x0 = iz + cz, iy + cy, ix + cx
                s = 0.0
                for a in range(-r, r + 1):
                    wa = 0.5 if a == 0 else 0.25
                    for b in range(-r, r + 1):
                        wb = wa * (0.5 if b == 0 else 0.25) if sobel else 1.0
                        if comp == 0:  # smoothed across z and y
                            z, y, x = min(max(z0 + a, 0), D - 1), min(max(y0 + b, 0), H - 1), x0
                        elif comp == 1:  # across z and x
                            z, y, x = min(max(z0 + a, 0), D - 1), y0, min(max(x0 + b, 0), W - 1)
                        else:  # across y and x
                            z, y, x = z0, min(max(y0 + a, 0), H - 1), min(max(x0 + b, 0), W - 1)
                        s += wb * _diff(vol, z, y, x, comp, D, H, W)
                acc += w * s
    return acc


@numba.njit(cache=True, fastmath=_FASTMATH, error_model="numpy", inline="always")
def gradient_at(vol, ux, uy, uz, sobel, gs):
    """The world gradient ``(x, y, z)`` at voxel coordinates ``(ux, uy, uz)``, computed from the scalar voxels around
    it: equal (to float rounding) to reading :func:`gradient_volume` of ``central`` or ``sobel`` kind trilinearly
    there, without storing it. ``gs [3]``: world gradient per level difference per voxel along ``(x, y, z)`` (the
    store's scale over the voxel's world size)."""
    D, H, W = vol.shape
    ix = min(int(ux), W - 2)
    iy = min(int(uy), H - 2)
    iz = min(int(uz), D - 2)
    fx, fy, fz = ux - ix, uy - iy, uz - iz
    gx = _component(vol, ix, iy, iz, fx, fy, fz, 0, sobel, D, H, W) * gs[0]
    gy = _component(vol, ix, iy, iz, fx, fy, fz, 1, sobel, D, H, W) * gs[1]
    gz = _component(vol, ix, iy, iz, fx, fy, fz, 2, sobel, D, H, W) * gs[2]
    return gx, gy, gz
