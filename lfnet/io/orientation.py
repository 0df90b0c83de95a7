"""Array axes → lfnet's world axes (z = anterior, y = superior, x = the subject's left; DESIGN §4), shared by every
reader whose file says which way its axes point (NIfTI, NRRD, MetaImage, DICOM, InVesalius)."""

from __future__ import annotations

import numpy as np

__all__ = ["orient_by_directions", "ras_to_world"]


def ras_to_world(data: np.ndarray, zooms: tuple[float, float, float]):
    """Array with axes (R, A, S) (RAS+ canonical) → world (z=A, y=S, x=L) and matching spacing."""
    # (R, A, S) -> (A, S, R); then flip R so that +x is the subject's left
    world = np.transpose(data, (1, 2, 0))[:, :, ::-1]
    spacing = (zooms[1], zooms[2], zooms[0])
    # a view, not a copy: a memory-mapped file stays mapped until the compact store reads it once
    # (lfnet.io.store); the float mapping of a small volume makes its own contiguous array
    return world, spacing


def orient_by_directions(data: np.ndarray, directions: np.ndarray, spacing_ijk: np.ndarray, lps: bool):
    """Reorder/flip array axes (i, j, k) given each axis' direction so they point R, A, S (then world)."""
    directions = np.asarray(directions, dtype=np.float64)
    if lps:  # LPS world (DICOM/ITK) -> RAS
        directions = directions * np.array([-1.0, -1.0, 1.0])
    order = []
    flips = []
    for ras_axis in range(3):
        # the array axis whose direction is most aligned with this RAS axis
        scores = np.abs(directions[:, ras_axis])
        for used in order:
            scores[used] = -1.0
        ax = int(np.argmax(scores))
        order.append(ax)
        flips.append(directions[ax, ras_axis] < 0)
    out = np.transpose(data, order)
    for i, flip in enumerate(flips):
        if flip:
            out = np.flip(out, axis=i)
    zooms = tuple(float(spacing_ijk[a]) for a in order)
    return ras_to_world(out, zooms)
