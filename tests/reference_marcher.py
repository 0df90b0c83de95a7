"""A slow, obviously-correct per-ray loop marcher written straight from DESIGN §3, used as test oracle.

It shares nothing with lfnet.render but the camera's rays: its own box intersection (the whole volume
box, no empty-space skipping), its own trilinear interpolation, the *exact* piecewise-linear TF and the
opacity correction formula evaluated per sample.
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


def reference_render(volume, tf, camera, view: int, step: float, termination: float = 2.0, thresholds=(0.35, 0.8)):
    """Returns ``rgb [H, W, 3]`` (no background), ``alpha [H, W]``, ``two_layer eye depth [H, W]`` (inf: none)."""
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
        for k in range(math.ceil(t0 / step), math.floor(t1 / step) + 1):
            t = k * step
            v = trilinear(vol, (o + t * d - box_min) * vpw)
            rgba = tf(np.array(v))
            a = 1.0 - (1.0 - rgba[3]) ** (step / unit)
            w = (1.0 - acc) * a
            col += w * rgba[:3]
            acc += w
            if a > 0:
                if z_low == math.inf and acc >= thresholds[0]:
                    z_low = t * zpt_all[r]
                if z_high == math.inf and acc >= thresholds[1]:
                    z_high = t * zpt_all[r]
            if acc >= termination:
                break
        rgb[r], alpha[r] = col, acc
        depth[r] = z_high if z_high < math.inf else z_low
    shape = (camera.height, camera.width)
    return rgb.reshape(*shape, 3), alpha.reshape(shape), depth.reshape(shape)
