"""A slow, obviously-correct per-ray loop marcher written straight from DESIGN §3, used as test oracle.

It shares nothing with lfnet.render but the camera's rays: its own box intersection (the whole volume
box, no empty-space skipping), its own trilinear interpolation, the *exact* piecewise-linear TF and the
opacity correction formula evaluated per sample. With ``preintegrated=True`` each sample's slab
``[t − Δs/2, t + Δs/2]`` (ends kept inside the box and the camera's range) is integrated by direct quadrature
of the emission–absorption model along the straight line between its two end values (no table).
"""

from __future__ import annotations

import math

import numpy as np


def trilinear(vol: np.ndarray, u: np.ndarray) -> float:
    """``vol [D, H, W]`` at voxel coordinates ``u = (x, y, z)``, clamped to the grid."""
    D, H, W = vol.shape
    x = min(max(u[0], 0.0), W - 1.0)
    y = min(max(u[1], 0.0), H - 1.0)
    z = min(max(u[2], 0.0), D - 1.0)
    x0, y0, z0 = min(int(x), W - 2), min(int(y), H - 2), min(int(z), D - 2)
    fx, fy, fz = x - x0, y - y0, z - z0
    out = 0.0
    for dz, wz in ((0, 1 - fz), (1, fz)):
        for dy, wy in ((0, 1 - fy), (1, fy)):
            for dx, wx in ((0, 1 - fx), (1, fx)):
                out += wz * wy * wx * float(vol[z0 + dz, y0 + dy, x0 + dx])
    return out


def slab_integral(tf, front: float, back: float, length: float, n: int = 256) -> tuple[np.ndarray, float]:
    """Premultiplied colour and opacity of a slab ``length`` opacity units long over which the scalar runs
    linearly from ``front`` to ``back``: midpoint quadrature in ``n`` pieces, each absorbing exactly."""
    s = front + (np.arange(n) + 0.5) / n * (back - front)
    rgba = tf(s)
    with np.errstate(divide="ignore"):
        depth = -np.log1p(-np.minimum(rgba[:, 3], 1.0)) * length / n  # optical depth of each piece
    depth = np.minimum(depth, 1e300)
    before = np.exp(-(np.cumsum(depth) - depth))
    w = before * -np.expm1(-depth)
    return (w[:, None] * rgba[:, :3]).sum(0), float(1.0 - np.exp(-depth.sum()))


def reference_render(volume, tf, camera, view: int, step: float, termination: float = 2.0, thresholds=(0.35, 0.8),
                     preintegrated: bool = False, offsets=None):  # fmt: skip
    """Returns ``rgb [H, W, 3]`` (no background), ``alpha [H, W]``, ``two_layer eye depth [H, W]`` (inf: none).

    ``offsets`` (``[H·W]``, fractions of a step) shift each ray's lattice to ``t_k = (k + j)·Δs``.
    """
    vol = volume.numpy().astype(np.float64)
    D, H, W = vol.shape
    ez, ey, ex = volume.extent
    box_min = np.array([-ex / 2, -ey / 2, -ez / 2])
    box_max = -box_min
    vpw = np.array([(W - 1) / ex, (H - 1) / ey, (D - 1) / ez])
    unit = volume.unit_distance
    rays = camera.rays([view], dtype=__import__("torch").float64)
    o_all, d_all = rays.origins.numpy(), rays.directions.numpy()
    zpt_all, tmin_all, tmax_all = rays.z_per_t.numpy(), rays.t_min.numpy(), rays.t_max.numpy()
    rgb = np.zeros((camera.height * camera.width, 3))
    alpha = np.zeros(camera.height * camera.width)
    depth = np.full(camera.height * camera.width, math.inf)
    for r in range(len(o_all)):
        o, d = o_all[r], d_all[r]
        t0, t1 = tmin_all[r], tmax_all[r]
        j = 0.0 if offsets is None else float(offsets[r])
        for ax in range(3):
            if abs(d[ax]) < 1e-15:
                if not box_min[ax] <= o[ax] <= box_max[ax]:
                    t0, t1 = 1.0, 0.0
                continue
            a, b = sorted(((box_min[ax] - o[ax]) / d[ax], (box_max[ax] - o[ax]) / d[ax]))
            t0, t1 = max(t0, a), min(t1, b)
        if t1 < t0:
            continue
        acc, col = 0.0, np.zeros(3)
        z_low = z_high = math.inf
        for k in range(math.ceil(t0 / step - j), math.floor(t1 / step - j) + 1):
            t = (k + j) * step
            if preintegrated:
                # the slab's ends, kept inside the box and the camera's range
                front = trilinear(vol, (o + max(t - step / 2, t0) * d - box_min) * vpw)
                back = trilinear(vol, (o + min(t + step / 2, t1) * d - box_min) * vpw)
                c, a = slab_integral(tf, front, back, step / unit)
                c = c / a if a > 0 else c
            else:
                rgba = tf(np.array(trilinear(vol, (o + t * d - box_min) * vpw)))
                c, a = rgba[:3], 1.0 - (1.0 - rgba[3]) ** (step / unit)
            w = (1.0 - acc) * a
            acc_before = acc
            col += w * c
            acc += w
            if a > 0:
                for level in thresholds:
                    if acc >= level and (z_low if level == thresholds[0] else z_high) == math.inf:
                        # a point sample reports its own depth; a slab interpolates the crossing inside itself
                        tz = t + ((level - acc_before) / w - 0.5) * step if preintegrated else t
                        tz = min(max(tz, t0), t1)
                        if level == thresholds[0]:
                            z_low = tz * zpt_all[r]
                        else:
                            z_high = tz * zpt_all[r]
            if acc >= termination:
                break
        rgb[r], alpha[r] = col, acc
        depth[r] = z_high if z_high < math.inf else z_low
    shape = (camera.height, camera.width)
    return rgb.reshape(*shape, 3), alpha.reshape(shape), depth.reshape(shape)
