"""Raw voxels → what a :class:`~lfnet.volume.Volume` holds: the checks, NaN/Inf replacement, the modality and
intensity mapping, and the choice between a float32 array in [0, 1] and 16-bit levels (:mod:`lfnet.io.store`).

:func:`lfnet.volume.load_volume` and ``Volume.from_array`` call :func:`map_voxels` and wrap what it returns; it
knows nothing of the ``Volume`` type (a floor below it, ``docs/architecture.md``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from lfnet.io.intensity import IntensityMapping, choose_mapping, detect_modality
from lfnet.io.store import VolumeStore, build_store

__all__ = ["COMPACT_MIN_VOXELS", "MappedVoxels", "map_voxels", "replace_nonfinite", "use_compact"]

#: ``compact="auto"`` holds a file with more voxels than this (161³) as 16-bit levels (:mod:`lfnet.io.store`): at 256³
#: the float32 Sobel gradient already delays the first lit picture by 3–6 s (docs/benchmarks.md, issue #31)
COMPACT_MIN_VOXELS = 1 << 22


@dataclass
class MappedVoxels:
    """Voxels ready for a volume: ``data`` (float32 in [0, 1]) or ``store`` (16-bit levels), never both; ``spacing``
    of the voxels held (a downsampled store's is ``f`` times the file's) and ``meta`` with ``modality``,
    ``modality_reason``, ``intensity`` (and ``nonfinite_voxels``, ``load_ms``, ``downsample`` where they apply)."""

    data: np.ndarray | None
    store: VolumeStore | None
    spacing: tuple[float, float, float]
    meta: dict


def replace_nonfinite(data: np.ndarray) -> tuple[np.ndarray, int]:
    """NaN and ±Inf voxels replaced by the lowest finite value (so intensity mapping makes them background, 0), and
    their count. A volume with no finite voxel becomes zeros (:mod:`lfnet.stability.scene_checks` warns).

    >>> replace_nonfinite(np.array([0.5, np.nan, 2.0, np.inf]))
    (array([0.5, 0.5, 2. , 0.5]), 2)
    """
    if not np.issubdtype(data.dtype, np.floating):
        return data, 0
    bad = ~np.isfinite(data)
    n = int(bad.sum())
    if n == 0:
        return data, 0
    fill = float(data[~bad].min()) if n < data.size else 0.0
    return np.where(bad, fill, data).astype(data.dtype, copy=False), n


def use_compact(compact, data: np.ndarray, normalise: bool, downsample: int) -> bool:
    """Whether ``volume.compact`` (``"auto"``, ``True``, ``False``) and ``volume.downsample`` ask for 16-bit levels."""
    if compact not in ("auto", True, False):
        raise ValueError(f"volume.compact must be auto, true or false; got {compact!r}")
    if int(downsample) != 1:
        if compact is False or not normalise:
            raise ValueError("volume.downsample needs a compact, normalised volume (volume.compact=auto or true)")
        return True
    return normalise and (compact is True or (compact == "auto" and data.size > COMPACT_MIN_VOXELS))


def map_voxels(data: np.ndarray, spacing, meta: dict, *, hint: str | None, keep: np.ndarray | None,
               normalise: bool, percentiles, intensity, where: str = "", compact=False,
               downsample: int = 1) -> MappedVoxels:  # fmt: skip
    """Raw voxels → :class:`MappedVoxels`: the checks, NaN/Inf replacement, modality and intensity mapping
    (``where`` prefixes the error messages); ``compact``: as 16-bit levels built slab by slab
    (:func:`lfnet.io.store.build_store`), ``downsample`` the mean of every ``f × f × f`` block."""
    if data.ndim != 3:
        raise ValueError(f"{where}expected a 3-D scalar volume, got an array of shape {data.shape}")
    if not np.issubdtype(data.dtype, np.number) or np.iscomplexobj(data):
        raise ValueError(f"{where}voxel type {data.dtype} is not a real number type")
    meta = dict(meta)
    data, nonfinite = replace_nonfinite(data)  # NaN/Inf voxels: counted, rendered as background, never propagated
    if nonfinite:
        meta["nonfinite_voxels"] = nonfinite
    if use_compact(compact, data, normalise, downsample):
        from lfnet.io.memory import check_store_fits

        t0 = time.perf_counter()
        check_store_fits(data.shape, int(downsample), where)  # refused in one line before the work, naming the knob
        modality, reason = detect_modality(data, hint=hint, keep=keep)
        mapping = choose_mapping(data, modality, percentiles, keep=keep, intensity=intensity)
        store = build_store(data, mapping.low, mapping.high, None if keep is None else ~keep, int(downsample))
        f = int(downsample)
        meta |= {"modality": modality, "modality_reason": reason, "intensity": mapping}
        meta["load_ms"] = 1e3 * (time.perf_counter() - t0)
        if f > 1:
            meta["downsample"] = f
        return MappedVoxels(None, store, tuple(f * float(sp) for sp in spacing), meta)  # type: ignore[arg-type]
    if normalise:
        modality, reason = detect_modality(data, hint=hint, keep=keep)
        mapping = choose_mapping(data, modality, percentiles, keep=keep, intensity=intensity)
        data = mapping(data, padding=None if keep is None else ~keep)
    else:
        modality, reason = (hint.upper(), "from the file") if hint else ("unknown", "normalise=False")
        mapping = IntensityMapping.identity()
    meta |= {"modality": modality, "modality_reason": reason, "intensity": mapping}
    return MappedVoxels(np.ascontiguousarray(data, dtype=np.float32), None, spacing, meta)
