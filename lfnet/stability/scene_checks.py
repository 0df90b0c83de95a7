"""Warnings where the output cannot mean much: checked from the scene's geometry before anything is rendered.

:func:`scene_warnings` returns one line per finding (each found once); ``lfnet-synth`` prints them as
``warning: …`` on stderr and records them in ``timings.json`` under ``warnings`` (:func:`emit`). The checks
(``docs/stability.md``):

- the eye inside the volume's box, or the box reaching nearer than the near plane (its front is cut away);
- views that miss the volume's box entirely (every corner outside one plane of the view's frustum: a sure miss);
- a baseline so wide that the largest disparity moves a point further than the image is wide (or high);
- a step smaller than 1/64 voxel (slow for nothing) or larger than 4 voxels (structures skipped);
- a field of view (vertical or horizontal) within 1° of 0° or 180°;
- a constant volume, or one whose voxels were all NaN or Inf (NaN/Inf voxels are replaced when a file is read,
  :func:`lfnet.volume.load_volume`, and counted in ``volume.meta["nonfinite_voxels"]``).
"""

from __future__ import annotations

import contextlib
import sys
import warnings
from collections.abc import Callable, Iterable

import numpy as np

__all__ = ["STEP_RANGE_VOXELS", "box_corners", "emit", "missed_views", "once_each", "scene_warnings"]

#: the step, in voxels, outside which a warning is given
STEP_RANGE_VOXELS = (1.0 / 64.0, 4.0)
#: degrees from 0° or 180° within which a field of view warns
FOV_MARGIN_DEG = 1.0


def box_corners(volume) -> np.ndarray:
    """``[8, 3]`` world ``(x, y, z)`` corners of the volume's box (centred at the origin, DESIGN §4)."""
    ez, ey, ex = volume.extent
    half = np.array([ex, ey, ez], dtype=np.float64) / 2
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    return signs * half


def _local(camera, corners: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Corners in each view's camera frame ``[V, 8, 3]``: (right, up, forward) components."""
    rel = corners[None, :, :] - positions[:, None, :]
    return rel @ np.asarray(camera._basis).T


def missed_views(volume, camera) -> list[int]:
    """Views whose frustum surely misses the volume's box: all eight corners beyond one of its six planes.

    Conservative: a view reported here sees only the background; one not reported may still miss by a corner.
    """
    V = camera.n_views
    positions = np.stack([camera.view_position(v) for v in range(V)])
    loc = _local(camera, box_corners(volume), positions)  # [V, 8, 3]
    x, y, z = loc[..., 0], loc[..., 1], loc[..., 2]
    tx, ty = camera.tan_half_fov_x, camera.tan_half_fov_y
    offs = np.asarray([camera.view_offset(v) for v in range(V)], dtype=np.float64)  # (dc, dr)
    if camera.convergence is not None:
        sx = -offs[:, 0] * camera.baseline / camera.convergence
        sy = offs[:, 1] * camera.baseline / camera.convergence
    else:
        sx = sy = np.zeros(V)
    sx, sy = sx[:, None], sy[:, None]
    start = camera.near if camera.clip_depth is None else max(camera.near, camera.clip_depth)
    outside = (
        (z < start).all(axis=1)
        | (z > camera.far).all(axis=1)
        | (x > (sx + tx) * z).all(axis=1)
        | (x < (sx - tx) * z).all(axis=1)
        | (y > (sy + ty) * z).all(axis=1)
        | (y < (sy - ty) * z).all(axis=1)
    )
    return [int(v) for v in np.flatnonzero(outside)]


def _eye_checks(volume, camera) -> list[str]:
    corners = box_corners(volume)
    half = corners.max(axis=0)
    positions = np.stack([camera.view_position(v) for v in range(camera.n_views)])
    inside = [v for v, p in enumerate(positions) if bool((np.abs(p) < half).all())]
    out = []
    if inside:
        which = "the reference eye" if camera.reference_view in inside else f"{len(inside)} view(s)"
        out.append(f"{which} inside the volume's box (camera.distance too small): rays start inside the volume and "
                   f"the near plane cuts it; the images show a cut-open volume")  # fmt: skip
    else:
        depth = float(_local(camera, corners, np.asarray(camera.eye)[None])[0, :, 2].min())
        if depth < camera.near:
            out.append(f"the volume's box reaches eye depth {depth:.3g}, nearer than the near plane "
                       f"(camera.near={camera.near:.3g}): its front is cut away")  # fmt: skip
    return out


def _disparity_check(volume, camera) -> list[str]:
    if camera.baseline == 0 or camera.n_views == 1:
        return []
    depth = _local(camera, box_corners(volume), np.asarray(camera.eye)[None])[0, :, 2]
    z = np.clip(np.array([depth.min(), depth.max()]), camera.near, camera.far)
    inv0 = 0.0 if camera.convergence is None else 1.0 / camera.convergence
    px_per_invz = camera.baseline * camera.width / (2.0 * camera.tan_half_fov_x)
    d = float(np.abs(px_per_invz * (1.0 / z - inv0)).max())  # pixels per grid step at the box's nearest/farthest
    r0, c0 = camera.reference_index
    reach_c, reach_r = max(c0, camera.cols - 1 - c0), max(r0, camera.rows - 1 - r0)
    shift_x, shift_y = d * reach_c, d * reach_r
    if shift_x > camera.width or shift_y > camera.height:
        return [f"camera.baseline={camera.baseline:.3g} is so wide that the largest disparity moves a point "
                f"{max(shift_x, shift_y):.3g} px in the outermost view, more than the image "
                f"({camera.width}×{camera.height}): the warp cannot mean much"]  # fmt: skip
    return []


def _step_check(volume, settings) -> list[str]:
    if settings is None:
        return []
    from lfnet.render.prepare import default_step

    step = float(settings.step) if settings.step is not None else default_step(volume)
    voxels = step / volume.unit_distance
    lo, hi = STEP_RANGE_VOXELS
    if voxels < lo:
        return [f"render.step={step:.3g} is {voxels:.3g} voxels, below 1/64 voxel: far slower than the image needs"]
    if voxels > hi:
        return [f"render.step={step:.3g} is {voxels:.3g} voxels, above 4 voxels: thin structures are skipped"]
    return []


def _fov_check(camera) -> list[str]:
    for name, fov in (("vertical", camera.fov_deg), ("horizontal", camera.fov_x_deg)):  # one line: the first found
        if fov < FOV_MARGIN_DEG or fov > 180.0 - FOV_MARGIN_DEG:
            edge, what = ("180", "the volume fills few pixels or none") if fov > 90 else ("0", "a tiny window")
            return [f"the {name} field of view is {fov:.4g}°, within 1° of {edge}° "
                    f"(camera.fov_deg={camera.fov_deg:g}): {what}"]  # fmt: skip
    return []


def _volume_check(volume) -> list[str]:
    total = int(np.prod(volume.shape))
    bad = int(volume.meta.get("nonfinite_voxels", 0) or 0)
    if bad >= total:
        return [f"the volume is all NaN or Inf ({bad} voxels, replaced by 0): the image is the background"]
    out = []
    if bad:
        out.append(f"{bad} of {total} voxels were NaN or Inf; they were replaced by the lowest finite value "
                   f"(rendered as background)")  # fmt: skip
    lo, hi = volume.value_range()  # (a compact volume: from its level counts, no copy)
    if lo == hi:
        out.append(f"the volume is constant ({lo:.3g} everywhere): no structure to see, no depth to warp by")
    return out


def scene_warnings(volume, camera, settings=None) -> list[str]:
    """One line per condition under which the output cannot mean much (see the module docstring); ``[]`` for a
    sound scene. ``settings`` (:class:`lfnet.render.RenderSettings`) adds the step check."""
    found = [*_volume_check(volume), *_eye_checks(volume, camera)]
    missed = missed_views(volume, camera)
    if missed:
        V = camera.n_views
        which = "every view" if len(missed) == V else f"{len(missed)} of {V} views"
        found.append(f"{which} miss the volume entirely (camera.baseline={camera.baseline:.3g}, "
                     f"camera.distance or direction): {'they show' if len(missed) < V else 'all show'} only the "
                     f"background")  # fmt: skip
    found += _disparity_check(volume, camera) + _step_check(volume, settings) + _fov_check(camera)
    return list(dict.fromkeys(found))  # once each, in order


def emit(messages: Iterable[str], seen: set | None = None, log: Callable[[str], None] | None = None) -> list[str]:
    """Print each message once as ``warning: …`` (one line) on stderr, or through ``log``; returns those printed.

    ``seen`` (a set kept by the caller) makes "once" hold across calls: a message already in it is not repeated.
    """
    seen = set() if seen is None else seen
    printed = []
    for m in messages:
        line = " ".join(str(m).split())
        if line in seen:
            continue
        seen.add(line)
        printed.append(line)
        if log is not None:
            log(f"warning: {line}")
        else:
            print(f"warning: {line}", file=sys.stderr, flush=True)
    return printed


@contextlib.contextmanager
def once_each(record: list[str]):
    """Collect the Python warnings that lfnet's own code raises inside the block and :func:`emit` each once, in one
    line, appending the new ones to ``record`` (``timings.json``'s ``warnings``); other libraries' warnings pass
    through untouched."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    ours, others = [], []
    for w in caught:
        (ours if "/lfnet/" in str(w.filename).replace("\\", "/") else others).append(w)
    for w in others:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    record += emit([str(w.message) for w in ours], seen=set(record))
