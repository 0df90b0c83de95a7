"""How far a synthesised light field is from the exact one, predicted without the exact one (DESIGN §7).

Per pixel of a warped view, the reliability terms (:mod:`lfnet.synthesis.reliability`) say by how many pixels the
read may be misplaced, ``m`` (the largest of the four terms, capped at ``cap_px``). A read misplaced by ``m``
pixels along the view's offset shows the colour found ``m`` pixels further on instead of its own, so its squared
error is about

    e(t) = ½ Σ± mean_c (I(s ± m·û) − I(s))²,

with ``s`` the position the backward warp reads, ``û`` the unit view offset and ``I`` the reference view (bilinear,
border clamped). Summed over a view and calibrated (:func:`view_mse`: a power law in the view's mean ``e``, fitted
offline on ``data_gen`` scenes by ``scripts/calibrate_prediction.py``; the shipped fit is ``calibration.json``), that
is the view's predicted mean squared error, hence its predicted PSNR. Re-cast pixels and reference views are exact (0).
With several references each target pixel takes its best candidate's prediction (the blend keeps the most
reliable read); with layers, the transparency term sees what the layers leave (as the re-cast score does).

The calibration has one scale per *family* (``single``, ``layers``, ``references``) and one for the planner's
quarter-resolution probe (:mod:`lfnet.synthesis.planner`), which predicts full-resolution light fields from
smaller images. Measured against the exact light field in docs/benchmarks.md ("Predicted error and planner").
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numba
import numpy as np
import torch

from lfnet.lightfield import view_offsets
from lfnet.synthesis.reliability import ReliabilitySettings, reliability_score_and_terms, score_settings

__all__ = [
    "CALIBRATION_FILE",
    "ErrorCalibration",
    "PredictedError",
    "load_calibration",
    "misplacement_error",
    "predicted_pixels",
    "summarise_prediction",
]

#: the calibration shipped with the package (refit: ``python scripts/calibrate_prediction.py``)
CALIBRATION_FILE = Path(__file__).with_name("calibration.json")
#: the most a predicted view's PSNR may reach (a view predicted without error)
PSNR_CAP = 60.0


@dataclass(frozen=True)
class ErrorCalibration:
    """The fitted mapping from the raw misplacement error to a mean squared error.

    Attributes:
        name: the fit's name (``timings.json["predicted"]["calibration"]``).
        cap_px: the largest misplacement counted, in pixels.
        scale: family (``single``, ``layers``, ``references``, and each with ``probe_`` for the planner) → scale.
        floor: the mean squared error of a view whose reads are all in place (resampling, shading).
        factor: the prediction runs at ``1 / factor`` of the resolution (block means; ``factor²`` times cheaper).
        fit: what the fit saw and how well it did (scenes, points, residuals), for the record.
    """

    name: str = "uncalibrated"
    cap_px: float = 8.0
    scale: dict = field(default_factory=lambda: {"single": 0.6})
    floor: float = 1e-6
    factor: int = 2
    fit: dict = field(default_factory=dict)

    def scale_of(self, family: str) -> float:
        if family in self.scale:
            return float(self.scale[family])
        base = family.removeprefix("probe_")
        return float(self.scale.get(base, self.scale.get("single", 0.6)))

    def to_dict(self) -> dict:
        return {"name": self.name, "cap_px": self.cap_px, "scale": dict(self.scale), "floor": self.floor,
                "factor": self.factor, "fit": self.fit}  # fmt: skip


@lru_cache(maxsize=4)
def load_calibration(path: str | None = None) -> ErrorCalibration:
    """The calibration at ``path`` (default: the shipped :data:`CALIBRATION_FILE`; uncalibrated defaults when the
    file is missing, named ``"uncalibrated"`` so that a record says so)."""
    p = Path(path) if path else CALIBRATION_FILE
    if not p.is_file():
        return ErrorCalibration()
    d = json.loads(p.read_text())
    return ErrorCalibration(name=d["name"], cap_px=float(d["cap_px"]), scale=dict(d["scale"]),
                            floor=float(d["floor"]), factor=int(d.get("factor", 2)), fit=d.get("fit", {}))  # fmt: skip


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _bilinear(img, c, x, y):  # pragma: no cover - compiled
    H, W = img.shape[1], img.shape[2]
    x = min(max(x, np.float32(0.0)), np.float32(W - 1))
    y = min(max(y, np.float32(0.0)), np.float32(H - 1))
    x0 = min(int(x), max(W - 2, 0))
    y0 = min(int(y), max(H - 2, 0))
    x1 = min(x0 + 1, W - 1)
    y1 = min(y0 + 1, H - 1)
    fx = x - np.float32(x0)
    fy = y - np.float32(y0)
    top = img[c, y0, x0] * (np.float32(1.0) - fx) + img[c, y0, x1] * fx
    bot = img[c, y1, x0] * (np.float32(1.0) - fx) + img[c, y1, x1] * fx
    return top * (np.float32(1.0) - fy) + bot * fy


@numba.njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
def _misplacement_kernel(colour, disp, shifts, mis, cap, out):  # pragma: no cover - compiled
    """colour [C, H, W], disp [H, W], shifts [V, 2] (Δcol, Δrow), mis [V, H, W] px → out [V, H, W]."""
    V = shifts.shape[0]
    C, H, W = colour.shape
    for v in numba.prange(V):
        dc, dr = shifts[v, 0], shifts[v, 1]
        mag = math.sqrt(dc * dc + dr * dr)
        if mag == 0.0:
            out[v] = 0.0
            continue
        ux = np.float32(dc / mag)
        uy = np.float32(dr / mag)
        for y in range(H):
            for x in range(W):
                d = disp[y, x]
                sx = np.float32(x) + d * dc
                sy = np.float32(y) + d * dr
                m = min(mis[v, y, x], cap)
                e = np.float32(0.0)
                if m > 0:
                    for c in range(C):
                        c0 = _bilinear(colour, c, sx, sy)
                        a = _bilinear(colour, c, sx + m * ux, sy + m * uy) - c0
                        b = _bilinear(colour, c, sx - m * ux, sy - m * uy) - c0
                        e += a * a + b * b
                out[v, y, x] = e / np.float32(2 * C)


def misplacement_error(colour: torch.Tensor, disparity: torch.Tensor, shifts: np.ndarray,
                       misplacement: np.ndarray, cap_px: float) -> np.ndarray:  # fmt: skip
    """``[V, H, W]`` float32: the raw squared error ``e`` of the module docstring for the views at ``shifts``.

    Args:
        colour: ``[3, H, W]`` the reference view; disparity: ``[1, H, W]`` the disparity the warp uses.
        shifts: ``[V, 2]`` ``(Δcol, Δrow)`` of each view from the reference.
        misplacement: ``[V, H, W]`` the largest reliability term of each read, pixels.
    """
    col = np.ascontiguousarray(colour.detach().reshape(-1, *colour.shape[-2:]).to("cpu", torch.float32).numpy())
    d = np.ascontiguousarray(disparity.detach().reshape(col.shape[-2:]).to("cpu", torch.float32).numpy())
    out = np.empty(misplacement.shape, np.float32)
    _misplacement_kernel(col, d, np.ascontiguousarray(shifts, dtype=np.float32),
                         np.ascontiguousarray(misplacement, dtype=np.float32), np.float32(cap_px), out)  # fmt: skip
    return out


def predicted_pixels(colour, disparity, front, alpha, grid, ref_index=None, views=None,
                     reliability: ReliabilitySettings | None = None, cap_px: float = 8.0) -> np.ndarray:  # fmt: skip
    """``[V', H, W]``: the raw error ``e`` of every pixel of the views ``views`` (default all) warped from one
    reference at ``ref_index`` (default the grid's centre), from the reliability terms of its disparity, front
    and opacity (:func:`lfnet.synthesis.reliability.reliability_terms`)."""
    rows, cols = grid
    ref_index = ref_index or (rows // 2, cols // 2)
    s = score_settings(reliability, ranking_only=False)
    shifts = view_offsets(grid, ref_index, dtype=torch.float32).numpy()
    if views is not None:
        shifts = shifts[np.asarray(list(views), dtype=np.int64)]
    largest = reliability_score_and_terms(disparity, grid, front, alpha, s, colour, ref_index=ref_index, views=views,
                                          largest_only=True)[1][0]  # fmt: skip
    return misplacement_error(colour, disparity, shifts, largest.numpy(), cap_px)


@dataclass
class PredictedError:
    """``timings.json["predicted"]``: the predicted PSNR per view and its mean over the non-reference views.

    ``raw_total`` and ``raw_remaining`` (per view: the mean raw error of all reads, and of the reads left after
    re-casting) are what the calibration fits on; they stay out of :meth:`to_dict`."""

    psnr: float
    per_view: list
    calibration: str
    family: str
    ms: float = 0.0
    raw_total: np.ndarray | None = field(default=None, repr=False)
    raw_remaining: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        return {"psnr": self.psnr, "per_view": self.per_view, "calibration": self.calibration,
                "family": self.family, "ms": self.ms}  # fmt: skip


def view_mse(total: np.ndarray, remaining: np.ndarray, recast_share: np.ndarray, family: str,
             calibration: ErrorCalibration) -> np.ndarray:  # fmt: skip
    """Per view, the predicted mean squared error from its mean raw error before (``total``) and after
    (``remaining``) re-casting, and the share of its pixels re-cast:

        scale · total^power · (remaining / total)^recast_power + floor · (1 − share).

    ``power`` < 1: the raw error grows faster with a view's distance than the true error does (measured: the
    per-view slope of log error on log raw error is 0.3–1); ``recast_power`` > 1: re-casting removes more of the
    true error than of the raw error, because the re-cast ranking and the raw error disagree on the worst pixels
    less than their levels do."""
    k, floor = calibration.scale_of(family), calibration.floor
    fit = calibration.fit
    probe = family.startswith("probe_")
    if probe:
        floor = float(fit.get("probe_floor", floor))
    power = float(fit.get("probe_power" if probe else "power", 1.0))
    recast_power = float(fit.get("probe_recast_power" if probe else "recast_power", 1.0))
    ratio = np.clip(remaining / np.maximum(total, 1e-12), 1e-6, 1.0)
    return k * np.power(total + 1e-8, power) * np.power(ratio, recast_power) + floor * (1.0 - recast_share)


def summarise_prediction(raw: np.ndarray, exact_views, recast_mask: np.ndarray | None, family: str,
                         calibration: ErrorCalibration, t0: float | None = None) -> PredictedError:  # fmt: skip
    """Per-view predicted PSNR from the raw errors ``raw [V, H, W]`` (zero on ``exact_views``), the re-cast pixels
    (``recast_mask [V, H, W]`` float share of each pixel re-cast, or ``None``) and the family's calibration."""
    V = raw.shape[0]
    total = raw.reshape(V, -1).mean(axis=1).astype(np.float64)
    if recast_mask is None:
        remaining, share = total, np.zeros(V)
    else:
        remaining = (raw * (1.0 - recast_mask)).reshape(V, -1).mean(axis=1).astype(np.float64)
        share = recast_mask.reshape(V, -1).mean(axis=1).astype(np.float64)
    mse = view_mse(total, remaining, share, family, calibration)
    exact = {int(v) for v in np.atleast_1d(exact_views)}
    per_view = [None if v in exact else psnr_of(float(mse[v])) for v in range(V)]
    vals = [p for p in per_view if p is not None]
    ms = 1e3 * (time.perf_counter() - t0) if t0 is not None else 0.0
    return PredictedError(float(np.mean(vals)) if vals else PSNR_CAP, per_view, calibration.name, family, ms,
                          total, remaining)  # fmt: skip


def psnr_of(mse: float) -> float:
    """PSNR (dB, peak 1) of a mean squared error, capped at :data:`PSNR_CAP`."""
    return min(PSNR_CAP, 10.0 * math.log10(1.0 / max(mse, 1e-12)))


def downsample(x: torch.Tensor, factor: int) -> torch.Tensor:
    """``[C, H, W]`` → ``[C, H // f, W // f]``: the mean of each ``f × f`` block (the prediction's resolution)."""
    if factor == 1:
        return x
    H, W = x.shape[-2:]
    h, w = H // factor, W // factor
    a = x.detach().reshape(-1, H, W)[:, : h * factor, : w * factor].to("cpu", torch.float32).numpy()
    return torch.from_numpy(np.ascontiguousarray(a.reshape(-1, h, factor, w, factor).mean(axis=(2, 4))))


def _recast_mask(flat: torch.Tensor, shape: tuple[int, int, int], factor: int) -> np.ndarray | None:
    """The share of each prediction pixel (``factor × factor`` block) that was re-cast."""
    if flat is None or not flat.numel():
        return None
    V, H, W = shape
    mask = np.zeros(V * H * W, np.float32)
    mask[flat.cpu().numpy()] = 1.0
    h, w = H // factor, W // factor
    m = mask.reshape(V, H, W)[:, : h * factor, : w * factor]
    return m.reshape(V, h, factor, w, factor).mean(axis=(2, 4))


def predict_single(colour, disparity, front, alpha, grid, *, recast_pixels=None, layers: bool = False,
                   reliability=None, calibration: ErrorCalibration | None = None) -> PredictedError:  # fmt: skip
    """The predicted error of a one-reference synthesis (the grid's centre reference); ``front``: the front's
    disparity the re-cast score uses (with layers: the disparity plus the layers' largest span)."""
    t0 = time.perf_counter()
    cal = calibration or load_calibration()
    f = cal.factor
    H, W = colour.shape[-2:]
    small = [downsample(x, f) for x in (colour, disparity, front, alpha)]
    small[1], small[2] = small[1] / f, small[2] / f  # disparities in the prediction's pixels
    raw = predicted_pixels(*small, grid, reliability=reliability, cap_px=cal.cap_px)
    rows, cols = grid
    ref = (rows // 2) * cols + cols // 2
    family = "layers" if layers else "single"
    mask = _recast_mask(recast_pixels, (rows * cols, H, W), f)
    return summarise_prediction(raw, [ref], mask, family, cal, t0)


def predict_references(references: list[tuple], grid, pairs, *, recast_pixels=None, reliability=None,
                       calibration: ErrorCalibration | None = None) -> PredictedError:  # fmt: skip
    """The predicted error of a synthesis from several references: ``references`` lists each reference's
    ``(view, colour, disparity, front, alpha)``; ``pairs`` each view's candidates
    (:func:`lfnet.synthesis.references.nearest_references`). A target pixel takes its best candidate's raw error
    (the blend keeps the most reliable read)."""
    t0 = time.perf_counter()
    cal = calibration or load_calibration()
    f = cal.factor
    rows, cols = grid
    H, W = references[0][1].shape[-2:]
    raw = None
    for k, (view, *maps) in enumerate(references):
        targets = [v for v, p in enumerate(pairs) if any(r == k for r, _ in p) and v != view]
        if not targets:
            continue
        col, disp, front, alpha = (downsample(x, f) for x in maps)
        e = predicted_pixels(col, disp / f, front / f, alpha, grid, ref_index=(view // cols, view % cols),
                             views=targets, reliability=reliability, cap_px=cal.cap_px)  # fmt: skip
        if raw is None:
            raw = np.full((rows * cols, *e.shape[-2:]), np.inf, np.float32)
        raw[targets] = np.minimum(raw[targets], e)
    views = [r[0] for r in references]
    raw[views] = 0.0
    raw[~np.isfinite(raw)] = 0.0
    mask = _recast_mask(recast_pixels, (rows * cols, H, W), f)
    return summarise_prediction(raw, views, mask, "references", cal, t0)
