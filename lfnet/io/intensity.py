"""Modality detection and the mapping of raw intensities to lfnet's normalised [0, 1].

Transfer functions work on normalised intensity in [0, 1] (DESIGN §3). How raw values get there depends on
what they mean:

- **CT** stores Hounsfield units (HU: air −1000, water 0, bone ≥ 300), a physical scale. It is mapped
  through one *fixed* window, :data:`CT_WINDOW` = [−1024, 3071] HU (the 12-bit range scanners write;
  3D Slicer's CT presets span it too), so that a CT preset keyed in HU means the same tissue in every study.
  Padding outside the scanner's field of view (−3024, −2048, ``PixelPaddingValue``) and air land at or
  below the window's low end, i.e. at 0, where every preset is transparent. The 4096-entry lookup table of
  the marcher then resolves one HU per entry.
- **MR** (and anything that is not CT) has no absolute scale: it keeps the robust percentile window
  (0.5 %–99.5 % by default) that lfnet has always used.

Detection (:func:`detect_modality`): a DICOM ``Modality`` (or another file's own modality field) wins;
otherwise a volume is taken as CT when its values look like HU — the minimum is ≤ −900 and there is an air
peak near −1000 (see :func:`looks_like_ct`). Everything else is reported as ``"unknown"`` and mapped like MR.

:class:`IntensityMapping` records what was done; ``mapping.to_dict()`` is what ``timings.json`` stores under
``"volume": {"modality": ..., "intensity": ...}`` (:func:`volume_record`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "CT_WINDOW",
    "IntensityMapping",
    "choose_mapping",
    "detect_modality",
    "looks_like_ct",
    "normalise_intensity",
    "volume_record",
]

#: The fixed CT window in HU mapped to [0, 1]: 4095 HU over a 4096-entry LUT is one HU per entry.
CT_WINDOW: tuple[float, float] = (-1024.0, 3071.0)

# detection rule constants (documented in looks_like_ct)
_CT_MIN_AT_MOST = -900.0
_PADDING_BELOW = -1100.0
_AIR_BAND = (-1100.0, -900.0)
_ABOVE_AIR_BAND = (-900.0, -700.0)
_MIN_AIR_FRACTION = 0.02
_MAX_SAMPLES = 2_000_000
#: larger integer volumes get their percentiles from a count of every value (lfnet.io.store.integer_percentiles,
#: equal to np.percentile to the last bits) rather than a float64 copy of the whole volume
_COUNT_PERCENTILES_ABOVE = 1 << 22


@dataclass(frozen=True)
class IntensityMapping:
    """A linear map of raw intensities onto [0, 1]: ``t = clip((raw − low) / (high − low), 0, 1)``.

    Attributes:
        kind: ``"ct_window"`` (fixed HU window), ``"percentile"`` (robust percentiles of this volume),
            ``"minmax"`` (its minimum and maximum) or ``"identity"`` (data already in [0, 1]).
        low, high: the raw values mapped to 0 and 1 (``low < high``, except for a constant volume).
        unit: the raw unit (``"HU"`` for CT, ``""`` otherwise).
        params: what produced ``low``/``high`` (e.g. ``{"percentiles": [0.5, 99.5]}``).

    Voxels flagged as padding map to 0 (transparent under every preset) whatever their raw value.

    >>> m = IntensityMapping("ct_window", -1024.0, 3071.0, unit="HU")
    >>> m(np.array([-3024.0, -1024.0, 1023.5, 3071.0])).tolist()
    [0.0, 0.0, 0.5, 1.0]
    >>> float(m.inverse(0.5))
    1023.5
    """

    kind: str
    low: float
    high: float
    unit: str = ""
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in ("ct_window", "percentile", "minmax", "identity"):
            raise ValueError(f"unknown intensity mapping kind {self.kind!r}")
        if not (math.isfinite(self.low) and math.isfinite(self.high)) or self.high < self.low:
            raise ValueError(f"intensity mapping needs finite low <= high; got low={self.low}, high={self.high}")

    @classmethod
    def ct(cls, window: tuple[float, float] = CT_WINDOW) -> IntensityMapping:
        """The fixed CT window (HU)."""
        return cls("ct_window", float(window[0]), float(window[1]), unit="HU", params={"window": list(window)})

    @classmethod
    def identity(cls) -> IntensityMapping:
        return cls("identity", 0.0, 1.0)

    def __call__(self, raw, padding: np.ndarray | None = None) -> np.ndarray:
        """Raw values → float32 in [0, 1]; ``padding`` (a boolean mask) → 0."""
        arr = np.asarray(raw, dtype=np.float64)
        if self.high <= self.low:
            out = np.zeros(arr.shape, np.float32)
        else:
            out = np.clip((arr - self.low) / (self.high - self.low), 0.0, 1.0).astype(np.float32)
        if padding is not None:
            out[np.asarray(padding, dtype=bool)] = 0.0
        return out

    def inverse(self, t):
        """Normalised intensity → raw value (e.g. HU) — the inverse of the linear part."""
        return self.low + np.asarray(t, dtype=np.float64) * (self.high - self.low)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "low": self.low, "high": self.high, "unit": self.unit, **self.params}


def _sample(data: np.ndarray, keep: np.ndarray | None) -> np.ndarray:
    """At most ~2 M values of ``data`` (a regular stride through the flattened array), padding removed."""
    data = np.asarray(data)
    if not data.flags.c_contiguous and data.ndim == 3 and data.size > _MAX_SAMPLES:
        # a reoriented view of a mapped file: a regular 3-D stride (flattening it would copy every voxel)
        s = max(1, round((data.size / _MAX_SAMPLES) ** (1 / 3)))
        vals = data[::s, ::s, ::s]
        if keep is not None:
            vals = vals[np.asarray(keep, dtype=bool)[::s, ::s, ::s]]
        return vals.reshape(-1).astype(np.float64)
    flat = data.reshape(-1)
    mask = None if keep is None else np.asarray(keep, dtype=bool).reshape(-1)
    step = max(1, flat.size // _MAX_SAMPLES)
    vals = flat[::step]
    if mask is not None:
        vals = vals[mask[::step]]
    return vals.astype(np.float64, copy=False)


def looks_like_ct(data: np.ndarray, keep: np.ndarray | None = None) -> tuple[bool, str]:
    """Whether raw values look like Hounsfield units.

    Rule: the minimum is ≤ −900, and among the values ≥ −1100 (lower ones are padding such as −3024 or
    −2048) at least 2 % lie in the air band [−1100, −900] and that band holds more voxels than the next one
    up, (−900, −700] — i.e. there is a mode near −1000 HU (air around the body, or in the lungs). An MR is
    non-negative (or z-scored near 0) and fails the first test.

    Args:
        data: raw voxel values.
        keep: optional boolean mask of voxels to consider (``False`` = known padding).

    Returns:
        ``(is_ct, reason)``, the reason a short sentence for logs and ``timings.json``.
    """
    vals = _sample(data, keep)
    if vals.size == 0:
        return False, "no voxels to inspect"
    vmin = float(vals.min())
    if vmin > _CT_MIN_AT_MOST:
        return False, f"minimum {vmin:.4g} > {_CT_MIN_AT_MOST:g} (not Hounsfield units)"
    core = vals[vals >= _PADDING_BELOW]
    if core.size == 0:
        return False, f"all values below {_PADDING_BELOW:g} (padding only)"
    air = np.count_nonzero((core >= _AIR_BAND[0]) & (core <= _AIR_BAND[1]))
    above = np.count_nonzero((core > _ABOVE_AIR_BAND[0]) & (core <= _ABOVE_AIR_BAND[1]))
    frac = air / core.size
    if frac >= _MIN_AIR_FRACTION and air > above:
        return True, f"HU-like: minimum {vmin:.4g}, {100 * frac:.1f}% of voxels in the air band near -1000"
    return False, f"minimum {vmin:.4g} but no air mode near -1000 ({100 * frac:.1f}% in [-1100, -900])"


def detect_modality(data: np.ndarray, hint: str | None = None, keep: np.ndarray | None = None) -> tuple[str, str]:
    """The volume's modality and why: ``("CT", reason)``, ``("MR", reason)``, ..., or ``("unknown", reason)``.

    A ``hint`` (DICOM ``Modality``, an InVesalius project's modality) wins; otherwise :func:`looks_like_ct`
    decides between ``"CT"`` and ``"unknown"`` (which is mapped like MR).
    """
    if hint:
        h = str(hint).strip().upper()
        return h, f"{h} from the file's modality field"
    is_ct, reason = looks_like_ct(data, keep)
    return ("CT" if is_ct else "unknown"), reason


def choose_mapping(
    data: np.ndarray,
    modality: str,
    percentiles: tuple[float, float] | None = (0.5, 99.5),
    keep: np.ndarray | None = None,
    intensity: str | IntensityMapping = "auto",
) -> IntensityMapping:
    """Pick the mapping for a volume.

    Args:
        data: raw values.
        modality: from :func:`detect_modality`.
        percentiles: the robust window for non-CT volumes (``None``: minimum and maximum).
        keep: optional boolean mask of non-padding voxels (padding is left out of the percentiles).
        intensity: ``"auto"`` (CT window for CT, percentiles otherwise), ``"ct"`` (force the CT window),
            ``"percentile"`` (force percentiles, also for CT — the old behaviour) or a ready
            :class:`IntensityMapping`.

    Raises:
        ValueError: for an unknown ``intensity`` or bad percentiles.
    """
    if isinstance(intensity, IntensityMapping):
        return intensity
    if intensity not in ("auto", "ct", "percentile"):
        raise ValueError(f"intensity must be 'auto', 'ct', 'percentile' or an IntensityMapping; got {intensity!r}")
    if intensity == "ct" or (intensity == "auto" and modality == "CT"):
        return IntensityMapping.ct()
    if percentiles is not None and np.asarray(data).size > _COUNT_PERCENTILES_ABOVE:
        from lfnet.io.store import integer_percentiles

        p_lo, p_hi = (float(p) for p in percentiles)
        if not (0.0 <= p_lo < p_hi <= 100.0):
            raise ValueError(f"percentiles must satisfy 0 <= low < high <= 100; got {percentiles}")
        counted = integer_percentiles(np.asarray(data), (p_lo, p_hi), keep)  # a large integer file: no float copy
        if counted is not None:
            return IntensityMapping("percentile", counted[0], max(counted), params={"percentiles": [p_lo, p_hi]})
    # the window uses every voxel (as normalise_intensity always did), not the detection sample
    vals = np.asarray(data, dtype=np.float64) if keep is None else np.asarray(data, dtype=np.float64)[keep]
    if vals.size == 0:
        return IntensityMapping("minmax", 0.0, 0.0)
    if percentiles is None:
        return IntensityMapping("minmax", float(vals.min()), float(vals.max()))
    p_lo, p_hi = (float(p) for p in percentiles)
    if not (0.0 <= p_lo < p_hi <= 100.0):
        raise ValueError(f"percentiles must satisfy 0 <= low < high <= 100; got {percentiles}")
    lo, hi = (float(v) for v in np.percentile(vals, [p_lo, p_hi]))
    return IntensityMapping("percentile", lo, max(lo, hi), params={"percentiles": [p_lo, p_hi]})


def normalise_intensity(data: np.ndarray, percentiles: tuple[float, float] | None = (0.5, 99.5)) -> np.ndarray:
    """Map raw intensities to [0, 1] by robust percentiles (values outside are clipped).

    Args:
        data: any real array.
        percentiles: lower and upper percentile mapped to 0 and 1; ``None`` uses the minimum and maximum.

    Returns:
        float32 array of the same shape in [0, 1]; a constant array maps to zeros.

    Raises:
        ValueError: for NaN/inf values or percentiles outside [0, 100] / not ascending.
    """
    arr = np.asarray(data, dtype=np.float64)
    if arr.size == 0:
        raise ValueError("cannot normalise an empty array")
    if not np.isfinite(arr).all():
        raise ValueError(f"volume contains {int((~np.isfinite(arr)).sum())} NaN or infinite voxels")
    if percentiles is None:
        lo, hi = float(arr.min()), float(arr.max())
    else:
        p_lo, p_hi = percentiles
        if not (0.0 <= p_lo < p_hi <= 100.0):
            raise ValueError(f"percentiles must satisfy 0 <= low < high <= 100; got {percentiles}")
        lo, hi = (float(v) for v in np.percentile(arr, [p_lo, p_hi]))
    if hi <= lo:
        return np.zeros(arr.shape, np.float32)
    return np.clip((arr - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)


def volume_record(volume) -> dict:
    """``{"modality": ..., "intensity": ...}`` for ``timings.json`` from a loaded :class:`~lfnet.volume.Volume`.

    ``intensity`` is :meth:`IntensityMapping.to_dict` (plus the detection reason), or ``None`` for a volume
    that did not come through :func:`lfnet.volume.load_volume` (a phantom, an array built in code).
    """
    meta = getattr(volume, "meta", None) or {}
    mapping = meta.get("intensity")
    if "modality" not in meta:  # built in memory: already normalised, nothing was detected or mapped
        return {"modality": "none", "intensity": {"kind": "as built", "reason": "a volume built in code (a phantom)"}}
    record = {"modality": meta["modality"], "intensity": None}
    if isinstance(mapping, IntensityMapping):
        record["intensity"] = {**mapping.to_dict(), "reason": meta.get("modality_reason", "")}
    for key in ("padding_voxels", "resampled"):
        if key in meta:
            record[key] = meta[key]
    return record
