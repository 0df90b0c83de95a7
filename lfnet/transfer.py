"""Transfer functions: piecewise-linear RGBA control points → lookup tables, presets and random TFs.

Convention (DESIGN §3, ``docs/conventions.md``):
    A transfer function maps normalised intensity in [0, 1] to RGBA with colour *not* premultiplied. Alpha is
    the opacity of a slab one *unit distance* thick (default: one voxel spacing along the volume's longest
    axis, i.e. VTK's ``ScalarOpacityUnitDistance``). The marcher interpolates intensity trilinearly *before*
    the lookup and corrects alpha for its step ``Δs`` as ``α = 1 − (1 − α_tf)^(Δs / unit)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["CT_PRESETS_HU", "TransferFunction", "correct_opacity", "default_preset"]

DEFAULT_LUT_SIZE = 4096


def _control_points(positions, rgba, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Control points as float64 arrays, checked: at least one, one RGBA each, finite, non-decreasing.

    ``what`` names the positions in the messages (``"positions"``, ``"data values"``).
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1)
    col = np.asarray(rgba, dtype=np.float64)
    if pos.size == 0:
        raise ValueError("a transfer function needs at least one control point")
    if col.shape != (pos.size, 4):
        raise ValueError(f"rgba must have shape ({pos.size}, 4) to match the {what}; got {col.shape}")
    if not (np.isfinite(pos).all() and np.isfinite(col).all()):
        raise ValueError(f"transfer function {what} and colours must not contain NaN or inf")
    if np.any(np.diff(pos) < 0):
        bad = int(np.argmax(np.diff(pos) < 0))
        raise ValueError(f"{what} must be non-decreasing; entry {bad + 1} ({pos[bad + 1]:.6g}) < entry {bad} "
                         f"({pos[bad]:.6g})")  # fmt: skip
    return pos, col


def correct_opacity(alpha: np.ndarray | torch.Tensor, step: float, unit: float):
    """Opacity of a slab ``step`` thick given the opacity ``alpha`` of a slab ``unit`` thick.

    ``1 − (1 − α)^(step / unit)``, evaluated as ``−expm1(r·log1p(−α))`` so that tiny opacities keep their
    precision; ``α = 1`` stays exactly 1.

    >>> float(correct_opacity(np.array(0.5), 2.0, 1.0))
    0.75
    """
    if not (step > 0 and unit > 0 and math.isfinite(step) and math.isfinite(unit)):
        raise ValueError(f"step and unit must be positive and finite; got step={step}, unit={unit}")
    ratio = step / unit
    if isinstance(alpha, torch.Tensor):
        a = alpha.clamp(0.0, 1.0)
        out = -torch.expm1(ratio * torch.log1p(-a.clamp(max=1.0 - 1e-12).double())).to(a.dtype)
        return torch.where(a >= 1.0, torch.ones_like(a), out)
    a = np.clip(np.asarray(alpha, dtype=np.float64), 0.0, 1.0)
    with np.errstate(divide="ignore"):
        out = -np.expm1(ratio * np.log1p(-np.minimum(a, 1.0 - 1e-15)))
    return np.where(a >= 1.0, 1.0, out)


@dataclass(frozen=True, eq=False)
class TransferFunction:
    """A piecewise-linear RGBA transfer function.

    Build it with :meth:`from_points`, :meth:`preset` or :meth:`random`; sample it with :meth:`lut`.

    Attributes:
        positions: ``[K]`` ascending control-point intensities in [0, 1].
        rgba: ``[K, 4]`` colours (not premultiplied) and unit-distance opacities in [0, 1].
        name: a label recorded in data sets.
    """

    positions: np.ndarray
    rgba: np.ndarray
    name: str = ""

    @classmethod
    def from_points(cls, positions, rgba, name: str = "") -> TransferFunction:
        """Build a TF from control points.

        Args:
            positions: ``K ≥ 1`` intensities, non-decreasing, in [0, 1] (two equal positions make a step).
            rgba: ``K`` RGBA 4-tuples in [0, 1].

        Raises:
            ValueError: for NaN, values outside [0, 1], positions that decrease, or mismatched lengths.

        >>> tf = TransferFunction.from_points([0.0, 1.0], [(0, 0, 0, 0), (1, 1, 1, 1)])
        >>> tf(np.array([0.5])).round(3).tolist()
        [[0.5, 0.5, 0.5, 0.5]]
        """
        pos, col = _control_points(positions, rgba, "positions")
        if pos.min() < 0.0 or pos.max() > 1.0:
            raise ValueError(f"positions must lie in [0, 1]; got [{pos.min():.4g}, {pos.max():.4g}]")
        if col.min() < 0.0 or col.max() > 1.0:
            raise ValueError(f"RGBA values must lie in [0, 1]; got [{col.min():.4g}, {col.max():.4g}]")
        return cls(pos, col, name)

    def __call__(self, intensity: np.ndarray) -> np.ndarray:
        """Exact piecewise-linear RGBA at the given intensities (clamped to the end points)."""
        x = np.clip(np.asarray(intensity, dtype=np.float64), 0.0, 1.0)
        if self.positions.size == 1:
            return np.broadcast_to(self.rgba[0], (*x.shape, 4)).copy()
        return np.stack([np.interp(x, self.positions, self.rgba[:, c]) for c in range(4)], axis=-1)

    def lut(self, size: int = DEFAULT_LUT_SIZE) -> np.ndarray:
        """``[size, 4]`` float32 table sampled at ``i / (size − 1)``; the marcher interpolates between entries."""
        if size < 2:
            raise ValueError(f"LUT size must be at least 2; got {size}")
        return self(np.linspace(0.0, 1.0, size)).astype(np.float32)

    def max_opacity(self) -> float:
        return float(self.rgba[:, 3].max())

    def to_dict(self) -> dict:
        return {"name": self.name, "positions": self.positions.tolist(), "rgba": self.rgba.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> TransferFunction:
        return cls.from_points(d["positions"], d["rgba"], d.get("name", ""))

    # ------------------------------------------------------------------ presets and random TFs
    @staticmethod
    def presets() -> list[str]:
        """Names accepted by :meth:`preset` (the phantoms' presets and the CT presets keyed in HU)."""
        return sorted([*_PRESETS, *CT_PRESETS_HU])

    @classmethod
    def preset(cls, name: str) -> TransferFunction:
        """A hand-designed TF: ``head_skin``, ``head_bone``, ``head_brain``, ``head_mixed``, ``heart_vessels``,
        ``heart_chambers``, ``grey_ramp`` (tuned to the phantoms), ``mr_default`` (MR under lfnet's percentile
        window), and the CT presets ``ct_skin``, ``ct_bone``, ``ct_soft_tissue``, ``ct_vessels`` (defined in HU
        in :data:`CT_PRESETS_HU`, converted through the fixed CT window of :mod:`lfnet.io.intensity`).

        Raises:
            ValueError: for an unknown name (the message lists the known ones).
        """
        if name in CT_PRESETS_HU:
            return cls.from_data_points(*zip(*CT_PRESETS_HU[name]), mapping=_ct_mapping(), name=name)
        if name not in _PRESETS:
            raise ValueError(f"unknown transfer-function preset {name!r}; known: {', '.join(cls.presets())}")
        pos, rgba = zip(*_PRESETS[name])
        return cls.from_points(pos, rgba, name=name)

    @classmethod
    def from_data_points(cls, values, rgba, mapping=None, name: str = "") -> TransferFunction:
        """A TF whose control points are given in *data* units (e.g. HU), mapped through ``mapping``.

        The piecewise-linear function of the data value is restricted exactly to the mapping's window: points
        outside ``[mapping.low, mapping.high]`` are dropped and the function's values at the window's ends are
        added, so voxels clipped to 0 (or 1) by the intensity mapping get the colour the data-space TF has at
        the window's end — what a renderer working in HU would show for them (padding and air stay clear).

        Args:
            values: ``K ≥ 1`` non-decreasing data values.
            rgba: ``K`` RGBA tuples in [0, 1].
            mapping: a :class:`~lfnet.io.intensity.IntensityMapping` (``None``: the values are already
                normalised intensities in [0, 1]).

        >>> from lfnet.io.intensity import IntensityMapping
        >>> tf = TransferFunction.from_data_points([-1000, 1000], [(0, 0, 0, 0), (1, 1, 1, 1)],
        ...                                        mapping=IntensityMapping.ct((-1000.0, 1000.0)))
        >>> tf.positions.tolist(), float(tf(np.array([0.5]))[0, 3])
        ([0.0, 1.0], 0.5)
        """
        x, col = _control_points(values, rgba, "data values")
        lo, hi = (0.0, 1.0) if mapping is None else (float(mapping.low), float(mapping.high))
        if hi <= lo:
            return cls.from_points([0.0], [np.clip(col[0], 0, 1)], name=name)

        def at(v: float) -> np.ndarray:
            if x.size == 1:
                return col[0]
            return np.asarray([np.interp(v, x, col[:, c]) for c in range(4)])

        inside = (x > lo) & (x < hi)
        xs = [lo, *x[inside].tolist(), hi]
        cs = [at(lo), *col[inside], at(hi)]
        pos = np.clip((np.asarray(xs) - lo) / (hi - lo), 0.0, 1.0)
        return cls.from_points(pos, np.clip(np.asarray(cs), 0.0, 1.0), name=name)

    @classmethod
    def from_file(cls, path, mapping=None, rescale: bool = False) -> TransferFunction:
        """Read a ParaView colour-map/opacity preset (``.json``) or an Inviwo transfer function (``.itf``).

        Data-space positions go through ``mapping`` (the volume's ``meta["intensity"]``), so a CT preset
        keyed in HU lands on the same tissue as in ParaView; see :mod:`lfnet.io.tf_files` for the details.

        Raises:
            FileNotFoundError: when the file is missing.
            ValueError: in one line for an unreadable or malformed file.
        """
        from lfnet.io.tf_files import read_transfer_function

        p = read_transfer_function(path, mapping=mapping, rescale=rescale)
        return cls.from_data_points(p.values, p.rgba, mapping=p.mapping, name=p.name)

    @classmethod
    def random(
        cls, seed: int, n_peaks: tuple[int, int] = (1, 4), max_opacity: tuple[float, float] = (0.15, 0.9)
    ) -> TransferFunction:
        """A plausible random TF: a few tent-shaped opacity peaks at random intensities with random colours.

        Peaks sit above the background range (intensity > 0.08) so the air around a volume stays clear,
        as in the paper's random TFs. The same ``seed`` always gives the same TF.
        """
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7F]))
        k = int(rng.integers(n_peaks[0], n_peaks[1] + 1))
        centres = np.sort(rng.uniform(0.12, 0.95, size=k))
        points: list[tuple[float, tuple[float, float, float, float]]] = [(0.0, (0.0, 0.0, 0.0, 0.0))]
        last = 0.0
        for c in centres:
            width = float(rng.uniform(0.02, 0.12))
            lo = max(c - width, last + 1e-3, 0.08)
            hi = min(c + width, 1.0)
            if hi <= lo + 2e-3:
                continue
            mid = 0.5 * (lo + hi)
            colour = tuple(float(v) for v in _random_colour(rng))
            opacity = float(rng.uniform(*max_opacity))
            points.append((lo, (*colour, 0.0)))
            points.append((mid, (*colour, opacity)))
            points.append((hi, (*colour, 0.0)))
            last = hi
        if points[-1][0] < 1.0:
            points.append((1.0, (0.0, 0.0, 0.0, 0.0)))
        pos, rgba = zip(*points)
        return cls.from_points(pos, rgba, name=f"random_{int(seed)}")


def _random_colour(rng: np.random.Generator) -> np.ndarray:
    """A saturated-enough random colour (HSV with moderate to high saturation and value)."""
    import colorsys

    h = rng.uniform(0, 1)
    s = rng.uniform(0.3, 0.9)
    v = rng.uniform(0.6, 1.0)
    return np.asarray(colorsys.hsv_to_rgb(h, s, v))


# Control points: (intensity, (r, g, b, alpha)), tuned to the phantoms' tissue tables
# (data_gen.phantoms.HEAD_TISSUES / HEART_TISSUES): head — air 0, cortical bone 0.05, CSF 0.18, muscle 0.35,
# grey matter 0.42, skin 0.5, white matter 0.62, marrow 0.75, fat 0.92; heart — lung 0.05, soft tissue 0.3,
# myocardium 0.45, veins 0.6, blood pool 0.85, pulmonary 0.92, aorta 0.95, coronaries 0.97.
_PRESETS: dict[str, list[tuple[float, tuple[float, float, float, float]]]] = {
    "head_skin": [  # an opaque skin surface
        (0.0, (0.0, 0.0, 0.0, 0.0)),
        (0.28, (0.85, 0.62, 0.52, 0.0)),
        (0.45, (0.95, 0.74, 0.62, 0.6)),
        (1.0, (1.0, 0.88, 0.78, 0.8)),
    ],
    "head_bone": [  # the skull's marrow (bright between dark cortical tables) over a faint skin
        (0.0, (0.0, 0.0, 0.0, 0.0)),
        (0.30, (0.9, 0.7, 0.6, 0.0)),
        (0.45, (0.9, 0.7, 0.6, 0.02)),
        (0.55, (0.9, 0.7, 0.6, 0.0)),
        (0.68, (0.95, 0.92, 0.8, 0.0)),
        (0.75, (0.98, 0.95, 0.85, 0.6)),
        (0.82, (0.95, 0.92, 0.8, 0.0)),
        (1.0, (0.0, 0.0, 0.0, 0.0)),
    ],
    "head_brain": [  # grey matter faint, white matter denser (seen through a clipping plane or the skull)
        (0.0, (0.0, 0.0, 0.0, 0.0)),
        (0.36, (0.8, 0.5, 0.5, 0.0)),
        (0.42, (0.85, 0.55, 0.55, 0.15)),
        (0.48, (0.9, 0.8, 0.7, 0.0)),
        (0.56, (0.95, 0.95, 0.9, 0.0)),
        (0.62, (0.95, 0.95, 0.9, 0.6)),
        (0.68, (0.95, 0.95, 0.9, 0.0)),
        (1.0, (0.0, 0.0, 0.0, 0.0)),
    ],
    "head_mixed": [  # semi-transparent skin and white matter in contrasting colours
        (0.0, (0.0, 0.0, 0.0, 0.0)),
        (0.30, (1.0, 0.8, 0.6, 0.0)),
        (0.45, (1.0, 0.8, 0.6, 0.06)),
        (0.52, (1.0, 0.8, 0.6, 0.0)),
        (0.57, (0.6, 0.4, 0.9, 0.0)),
        (0.62, (0.7, 0.5, 0.95, 0.35)),
        (0.67, (0.7, 0.5, 0.95, 0.0)),
        (1.0, (0.0, 0.0, 0.0, 0.0)),
    ],
    "heart_vessels": [  # contrast-filled blood pool and vessels
        (0.0, (0.0, 0.0, 0.0, 0.0)),
        (0.72, (0.7, 0.1, 0.1, 0.0)),
        (0.85, (0.85, 0.25, 0.2, 0.7)),
        (1.0, (1.0, 0.6, 0.5, 0.9)),
    ],
    "heart_chambers": [  # translucent myocardium around the blood pool
        (0.0, (0.0, 0.0, 0.0, 0.0)),
        (0.39, (0.6, 0.3, 0.25, 0.0)),
        (0.45, (0.75, 0.4, 0.3, 0.12)),
        (0.51, (0.75, 0.4, 0.3, 0.0)),
        (0.75, (0.9, 0.2, 0.2, 0.0)),
        (0.87, (1.0, 0.45, 0.35, 0.7)),
        (1.0, (1.0, 0.7, 0.6, 0.9)),
    ],
    "grey_ramp": [
        (0.0, (0.0, 0.0, 0.0, 0.0)),
        (1.0, (1.0, 1.0, 1.0, 1.0)),
    ],
}


def _ct_mapping():
    from lfnet.io.intensity import IntensityMapping

    return IntensityMapping.ct()


# CT presets in Hounsfield units: (HU, (r, g, b, alpha per voxel)). Modelled on 3D Slicer's volume-rendering
# presets (Modules/Loadable/VolumeRendering/Resources/presets.xml: CT-AAA, CT-Bone, CT-Muscle,
# CT-Coronary-Arteries-2, CT-Cardiac3): their colours, and their HU breakpoints where those stand on their
# own. Slicer relies on shading and gradient opacity; lfnet renders without them by default, so the
# opacity ramps start above the tissue a preset should look through (CT-Bone's ramp from -16 HU would
# make a head of soft tissue an opaque brown block here). Everything at or below -500 HU (air, lungs,
# padding such as -3024, which the CT window clips to -1024) is transparent in every preset.
CT_PRESETS_HU: dict[str, list[tuple[float, tuple[float, float, float, float]]]] = {
    "ct_skin": [  # the body's surface: an iso-surface-like ramp through the air/skin boundary
        (-1024.0, (0.0, 0.0, 0.0, 0.0)),
        (-500.0, (0.55, 0.25, 0.15, 0.0)),  # CT-Muscle's first colour
        (-300.0, (0.88, 0.60, 0.29, 0.45)),  # CT-AAA's / CT-Muscle's skin tone
        (-100.0, (0.95, 0.74, 0.62, 0.8)),
        (3071.0, (1.0, 0.88, 0.78, 0.8)),
    ],
    "ct_bone": [  # CT-Bone's colours (red-brown to bone white) on a ramp above soft tissue
        (-1024.0, (0.0, 0.0, 0.0, 0.0)),
        (150.0, (0.73, 0.25, 0.30, 0.0)),
        (300.0, (0.82, 0.55, 0.45, 0.35)),
        (641.4, (0.91, 0.82, 0.55, 0.72)),  # CT-Bone's middle point
        (3071.0, (1.0, 1.0, 1.0, 0.71)),
    ],
    "ct_soft_tissue": [  # CT-Muscle's colours: faint fat, translucent muscle/organs, opaque bone
        (-1024.0, (0.0, 0.0, 0.0, 0.0)),
        (-200.0, (0.55, 0.25, 0.15, 0.0)),
        (-80.0, (0.55, 0.25, 0.15, 0.003)),  # fat
        (20.0, (0.70, 0.35, 0.20, 0.01)),
        (80.0, (0.88, 0.60, 0.29, 0.04)),  # muscle, organs
        (220.0, (0.88, 0.60, 0.29, 0.05)),
        (420.0, (1.0, 0.94, 0.95, 0.6)),  # CT-Muscle's 419.7 HU point: bone
        (3071.0, (0.83, 0.66, 1.0, 0.8)),
    ],
    "ct_vessels": [  # contrast-enhanced blood (vessels, heart chambers): CT-Coronary-Arteries-2
        (-1024.0, (0.0, 0.0, 0.0, 0.0)),
        (142.7, (0.0, 0.0, 0.0, 0.0)),
        (145.0, (0.62, 0.0, 0.02, 0.12)),
        (192.2, (0.91, 0.45, 0.0, 0.56)),
        (217.2, (0.97, 0.81, 0.61, 0.78)),
        (384.3, (0.91, 0.91, 1.0, 0.83)),
        (3071.0, (1.0, 1.0, 1.0, 0.83)),
    ],
}

# MR has no absolute scale: under lfnet's percentile window (0.5 %-99.5 %) the background is near 0.
# Shape and colours after 3D Slicer's MR-Default (opacity 0 → 0.15 → 0.3 → 0.5, dark red to white).
_PRESETS["mr_default"] = [
    (0.0, (0.0, 0.0, 0.0, 0.0)),
    (0.08, (0.17, 0.0, 0.0, 0.0)),
    (0.15, (0.40, 0.15, 0.08, 0.15)),
    (0.35, (0.78, 0.61, 0.38, 0.3)),
    (0.6, (0.85, 0.84, 0.79, 0.375)),
    (1.0, (1.0, 1.0, 1.0, 0.5)),
]

_DEFAULT_PRESETS = {"CT": "ct_skin", "MR": "mr_default"}


def default_preset(modality: str | None) -> str | None:
    """The preset a volume of this modality gets when the user names none.

    ``"CT"`` → ``"ct_skin"`` (a CT looks like a CT with no options), ``"MR"`` and ``"unknown"`` (a file
    mapped by percentiles) → ``"mr_default"``; ``None`` (a phantom or an array built in code) → ``None``:
    the caller keeps its own choice (the phantom's ``head_skin`` / ``heart_vessels``).

    >>> default_preset("CT"), default_preset("MR"), default_preset(None)
    ('ct_skin', 'mr_default', None)
    """
    if modality is None:
        return None
    return _DEFAULT_PRESETS.get(str(modality).upper(), "mr_default")
