"""A level of detail and a region of an OME-Zarr pyramid for the views of one light-field camera (issue #37).

World frame: a pyramid is placed as its finest level would be (DESIGN §4: the box of level 0's voxel centres,
centred at the origin, its longest physical side 1), whatever level or region is read, so every level is drawn in
the same place and a region sits where it sits in the whole volume (:func:`world_frame`, :func:`region_frame`).

**Level** (:func:`choose_level`): the coarsest level whose voxel (its largest side) projects to at most one pixel
where the volume comes closest to any view of the grid: the light field's views sit up to ``B·(cols − 1) / 2`` from
the reference, and the nearest of them sets the pixel size, so no warped view sees coarser voxels than it resolves.

**Region** (:func:`view_region`): the bounding box of every view's frustum between the volume's nearest and
farthest depth, widened by ``margin`` of its size (for the re-cast rays and for sheared views: a sheared frustum
lies within the unsheared frusta of the grid's outer views up to twice the convergence distance) and by 2 voxels
for the trilinear reads, clipped to the level.

The camera is anything with ``n_views``, ``view_position(v)`` (the eye, world ``x, y, z``), ``forward``, ``right``,
``true_up``, ``tan_half_fov_x``, ``tan_half_fov_y``, ``height`` and ``near`` (:class:`lfnet.camera.LightFieldCamera`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["choose_level", "pixel_size", "region_frame", "view_region", "world_frame"]


def world_frame(pyr) -> dict:
    """The pyramid's placement: ``centre`` (physical ``z, y, x`` of the world origin), ``world_scale`` (world units
    per physical unit), ``unit_distance`` (the TF's opacity unit: one level-0 voxel along its longest side, world)."""
    first, last = pyr.physical_box(0)
    size = last - first
    longest = int(np.argmax(size))
    scale = 1.0 / float(size[longest])
    return {"centre": (first + last) / 2.0, "world_scale": scale,
            "unit_distance": float(pyr.levels[0].spacing[longest]) * scale}  # fmt: skip


def region_frame(pyr, level: int, region) -> dict:
    """``Volume.meta["frame"]`` of ``region`` (``[[z0, z1], [y0, y1], [x0, x1]]`` voxels) of ``level``: the world
    scale and opacity unit of the pyramid, and the world centre ``(z, y, x)`` of the region's box."""
    f = world_frame(pyr)
    lv = pyr.levels[level]
    o, s = np.asarray(lv.origin), np.asarray(lv.spacing)
    lo = o + np.array([a for a, _ in region]) * s
    hi = o + (np.array([b for _, b in region]) - 1) * s
    centre = ((lo + hi) / 2.0 - f["centre"]) * f["world_scale"]
    return {"world_scale": f["world_scale"], "unit_distance": f["unit_distance"],
            "centre": tuple(float(c) for c in centre)}  # fmt: skip


def _level_box_world(pyr, level: int) -> tuple[np.ndarray, np.ndarray]:
    """World ``(x, y, z)`` min and max of a level's voxel centres."""
    f = world_frame(pyr)
    first, last = pyr.physical_box(level)
    lo = (first - f["centre"]) * f["world_scale"]
    hi = (last - f["centre"]) * f["world_scale"]
    return lo[::-1].copy(), hi[::-1].copy()


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def _depth_range(camera, lo, hi) -> tuple[float, float]:
    """The nearest and farthest eye depth of the box over all views (at least the near plane)."""
    corners = _corners(lo, hi)
    fwd = np.asarray(camera.forward, np.float64)
    depths = [corners @ fwd - float(np.dot(camera.view_position(v), fwd)) for v in range(camera.n_views)]
    d = np.concatenate(depths)
    near = float(getattr(camera, "near", 1e-3))
    return max(near, float(d.min())), max(near, float(d.max()))


def pixel_size(camera, lo, hi) -> float:
    """The world size of one pixel where the box ``lo..hi`` (world ``x, y, z``) comes nearest to any view."""
    d_near, _ = _depth_range(camera, lo, hi)
    return 2.0 * d_near * float(camera.tan_half_fov_y) / int(camera.height)


def choose_level(pyr, camera, fits=lambda level: True) -> int:
    """The coarsest level whose voxel projects to at most one pixel (see the module docstring) among those
    ``fits(level)`` accepts; the finest that fits when none is fine enough; the coarsest when none fits."""
    lo, hi = _level_box_world(pyr, 0)
    px = pixel_size(camera, lo, hi)
    scale = world_frame(pyr)["world_scale"]
    fine = [lv.index for lv in pyr.levels if max(lv.spacing) * scale <= px * (1 + 1e-6)]
    want = max(fine) if fine else 0
    for k in range(want, len(pyr.levels)):
        if fits(k):
            return k
    return len(pyr.levels) - 1


def view_region(pyr, level: int, camera, margin: float = 0.05, pad: int = 2) -> list[list[int]]:
    """``[[z0, z1], [y0, y1], [x0, x1]]``: the voxels of ``level`` within the views' frusta (module docstring)."""
    lo, hi = _level_box_world(pyr, 0)
    d0, d1 = _depth_range(camera, lo, hi)
    fwd, right, up = (np.asarray(getattr(camera, a), np.float64) for a in ("forward", "right", "true_up"))
    tx, ty = float(camera.tan_half_fov_x), float(camera.tan_half_fov_y)
    pts = []
    for v in range(camera.n_views):
        eye = np.asarray(camera.view_position(v), np.float64)
        for d in (d0, d1):
            for sx in (-1, 1):
                for sy in (-1, 1):
                    pts.append(eye + d * (fwd + sx * tx * right + sy * ty * up))
    pts = np.asarray(pts)
    p_lo, p_hi = np.maximum(pts.min(axis=0), lo), np.minimum(pts.max(axis=0), hi)
    if np.any(p_lo > p_hi):  # the views miss the volume: its whole box (nothing to gain)
        p_lo, p_hi = lo, hi
    grow = margin * (p_hi - p_lo) + margin * 0.1 * (hi - lo)
    p_lo, p_hi = np.maximum(p_lo - grow, lo), np.minimum(p_hi + grow, hi)
    f = world_frame(pyr)
    lv = pyr.levels[level]
    o, s = np.asarray(lv.origin), np.asarray(lv.spacing)
    phys_lo = p_lo[::-1] / f["world_scale"] + f["centre"]  # (z, y, x)
    phys_hi = p_hi[::-1] / f["world_scale"] + f["centre"]
    i0 = np.floor((phys_lo - o) / s).astype(int) - pad
    i1 = np.ceil((phys_hi - o) / s).astype(int) + 1 + pad
    region = []
    for a, b, n in zip(i0, i1, lv.shape):
        a, b = max(0, int(a)), min(int(n), int(b))
        if b - a < 2:  # at least 2 voxels an axis (a Volume's minimum)
            a, b = max(0, min(a, n - 2)), min(n, max(b, a + 2))
        region.append([a, b])
    return region
