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

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["LevelRead", "choose_level", "pixel_size", "read_level", "region_frame", "view_region", "world_frame"]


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


@dataclass
class LevelRead:
    """What :func:`read_level` read: ``data`` (raw voxels of the level's region), its ``spacing``, ``meta``
    (``path``, ``frame``, ``pyramid``), the intensity ``mapping`` chosen on the coarsest level (or the ``intensity``
    given), the ``modality`` detected there (``None`` when not detected) and the open ``pyramid``."""

    data: np.ndarray
    spacing: tuple[float, float, float]
    meta: dict
    mapping: object
    modality: str | None
    pyramid: object


def read_level(path, *, level, memory_budget, camera, normalise: bool, percentiles, intensity) -> LevelRead:
    """An OME-Zarr pyramid's level (and, with a camera, the region of it the views see) as raw voxels, within
    ``memory_budget`` (see :func:`lfnet.volume.load_volume` for ``level``, ``memory_budget`` and ``camera``)."""
    from lfnet.io.intensity import choose_mapping, detect_modality
    from lfnet.io.memory import ResourceLimitError, default_memory_budget, format_bytes
    from lfnet.io.ome_zarr.read import describe, open_pyramid, parse_bytes

    budget = parse_bytes(memory_budget) or default_memory_budget()
    pyr = open_pyramid(path, cache_bytes=budget // 4)
    top = len(pyr.levels) - 1
    coarsest = pyr.levels[top]
    need = 4 * int(np.prod(coarsest.shape))  # its 16-bit levels and the decoded chunks they were read from
    if need > budget:
        raise ResourceLimitError(f"{path}: volume.memory_budget={format_bytes(budget)} is smaller than the coarsest "
                                 f"level needs ({'×'.join(map(str, coarsest.shape))} voxels: {format_bytes(need)}); "
                                 "raise the budget")  # fmt: skip
    for note in pyr.notes:
        warnings.warn(f"{path}: {note}", stacklevel=4)
    pinned = level not in ("auto", None)
    if pinned:
        try:
            k = int(level)
        except (TypeError, ValueError):
            raise ValueError(f"volume.level must be auto or a level number; got {level!r}") from None
        if not 0 <= k <= top:
            raise ValueError(f"{path}: volume.level={k}, but the pyramid has levels 0-{top} ({describe(pyr)})")

    def region_of(k):
        return view_region(pyr, k, camera) if camera is not None else [[0, n] for n in pyr.levels[k].shape]

    def fits(k):  # the held levels (2 bytes a voxel) and the decoded chunks read for them (the cache's half)
        return 2 * int(np.prod([b - a for a, b in region_of(k)])) <= budget // 2

    if not pinned:
        k = choose_level(pyr, camera, fits) if camera is not None else next((j for j in range(top + 1) if fits(j)), top)
    region = region_of(k)
    if pinned and not fits(k):
        need = 4 * int(np.prod([b - a for a, b in region]))
        size = "×".join(str(b - a) for a, b in region)
        raise ResourceLimitError(f"{path}: level {k} ({size} voxels, {format_bytes(need)} with its decoded chunks) "
                                 f"exceeds volume.memory_budget={format_bytes(budget)}: choose a coarser volume.level "
                                 "or raise the budget")  # fmt: skip
    # the intensity mapping from the coarsest level (always read, the same mapping whatever level is shown)
    low = pyr.read(top)
    raw = pyr.read(k, region)
    modality = None
    mapping = intensity
    if normalise and isinstance(intensity, str):
        modality, _reason = detect_modality(low, hint=None)
        mapping = choose_mapping(low, modality, percentiles, intensity=intensity)
    meta = {"path": str(path), "frame": region_frame(pyr, k, region),
            "pyramid": {"version": pyr.version, "level": k, "levels": len(pyr.levels), "region": region,
                        "level_shapes": [list(lv.shape) for lv in pyr.levels], "bytes_read": pyr.cache.bytes_read,
                        "cache_hits": pyr.cache.hits, "budget": budget, "notes": list(pyr.notes),
                        "pinned": pinned}}  # fmt: skip
    return LevelRead(raw, pyr.levels[k].spacing, meta, mapping, modality, pyr)
