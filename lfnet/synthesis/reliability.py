"""Where does the backward warp go wrong? A per-pixel reliability score from what the reference pass knows.

Without the truth, each target pixel ``t`` of view ``v`` (offset ``Δ = (Δcol, Δrow)`` grid steps) gets four named
terms, each an estimate in **pixels of misplacement**, divided by its threshold (``ReliabilitySettings``) so
that 1 means "as bad as the threshold". The score is the largest of the four; ``recast=auto`` re-casts every
pixel whose score is ≥ 1, a budget re-casts the highest scores first.

``disocclusion``
    Forward-project every reference pixel ``s`` to ``s − d(s)·Δ`` (where the surface it shows lands in view
    ``v``). A target pixel that no reference pixel lands on (coverage below ``min_coverage``) shows something the
    reference never saw: its value is ``hole_px`` (a fixed, large misplacement). A target pixel where a nearer
    surface (a larger landed disparity) lands than the disparity the backward warp reads there is an
    occlusion conflict: value ``(d_landed_max − d(t))·|Δ|``.
``footprint``
    The backward warp reads the reference bilinearly at ``t + d(t)·Δ``; when its 2×2 taps straddle a disparity
    jump, the blend mixes two surfaces that belong at different places: value ``(max − min of d over the
    taps)·|Δ|``.
``transparency``
    A semi-transparent ray has no single depth. The reference cast tracks a second heuristic (``first_hit``: where
    the ray starts to pick up opacity); where it is far from the depth the warp uses, the front of the ray is
    warped by the wrong disparity: value ``|d_front − d|·|Δ|`` at the source, counted only where the ray's
    accumulated opacity lies strictly between ``alpha_low`` and ``alpha_high`` (an opaque ray's colour comes
    from its surface, a transparent one shows nothing).
``outside``
    The source position ``t + d(t)·Δ`` lies outside the reference image and is clamped to its border
    (stretched): value = its distance outside, in pixels.

Misplacing a flat region costs nothing, so every term is weighted by the **colour contrast** at the source: the
largest range of any colour channel over the 3×3 reference pixels around the read, over ``contrast_min`` (capped
at 1); an occlusion conflict is weighted by the colour difference between the nearer surface that lands there
and the colour the warp reads instead. A black background that the warp stretches is not worth a ray; an edge
between two tissues is. The reference view itself is exact (score 0). Conventions: DESIGN §3 (views in index
order, ``Δrow`` positive downwards, disparity in pixels per grid step, positive in front of the convergence plane).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numba
import numpy as np
import torch

from lfnet.lightfield import view_offsets
from lfnet.synthesis.gather_score import colour_gap, gather_score

__all__ = [
    "SCORE_METHODS",
    "TERMS",
    "ReliabilitySettings",
    "contrast_weight",
    "reliability_score",
    "reliability_score_and_terms",
    "reliability_terms",
    "score_settings",
]

#: the named terms, in the order of :func:`reliability_terms`' first axis
TERMS = ("disocclusion", "footprint", "transparency", "outside")
#: how the score is computed (``ReliabilitySettings.method``)
SCORE_METHODS = ("auto", "gather", "splat")


@dataclass(frozen=True)
class ReliabilitySettings:
    """Thresholds of the reliability terms, each in pixels of misplacement (score 1 = at the threshold).

    Args:
        disocclusion_px, footprint_px, transparency_px, outside_px: the four thresholds.
        hole_px: the misplacement given to a pixel no reference pixel lands on.
        min_coverage: forward-splat weight below which a target pixel counts as a hole.
        alpha_low, alpha_high: the accumulated-opacity range where a ray counts as semi-transparent.
        contrast_min: the colour range around the read at which a term counts in full (less: scaled down).
        method: ``"gather"`` (the score from what the warp reads, :mod:`lfnet.synthesis.gather_score`: cheaper, an
            uncalibrated ranking), ``"splat"`` (the forward splat of this module; the terms always come from it) or
            ``"auto"`` (the default: the gather where only the ranking counts, a re-cast budget, and the splat
            otherwise: ``recast=auto``'s threshold, the multi-reference blend; :func:`score_settings`).
        land_px: the gather's test that a nearer surface lands on a pixel, in pixels of misplacement (its probes'
            tolerance and its landing search's step).
        relocation: the weight of the gather's relocation term (:mod:`lfnet.synthesis.gather_score`: the squared
            colour change from what the warp shows to the surface that lands there, over ``contrast_min²``),
            added to the largest term; 0 turns it off. What it gains on the heart and the 4× baseline, and what
            it costs, is measured in docs/benchmarks.md ("At its cost floor").
        view_balance: the gather's ranking divides each view's scores by the view's mean score to this power
            (the mean of the views' PSNR gains most where a view's error is small); 0 turns it off, and a
            thresholded score never has it (:func:`score_settings`).
        saturate: the gather's terms saturate at this score (``x·S / (S + x)`` before the contrast weight: a
            misplaced edge is at most all wrong); 0, the default: they do not. Measured at 2 (1 px at the default
            thresholds): +0.1 to +1.7 points of the oracle's gain on the head, the heart and the 4× baseline at 2 %
            and 5 %, but 2.4 dB lost at 10 % on the 4× baseline (docs/benchmarks.md).
    """

    disocclusion_px: float = 0.5
    footprint_px: float = 0.5
    transparency_px: float = 0.75
    outside_px: float = 0.5
    hole_px: float = 8.0
    min_coverage: float = 0.6
    alpha_low: float = 0.02
    alpha_high: float = 0.98
    contrast_min: float = 0.1
    method: str = "auto"
    land_px: float = 0.5
    relocation: float = 1.0
    view_balance: float = 1.0
    saturate: float = 0.0

    def __post_init__(self) -> None:
        if self.method not in SCORE_METHODS:
            raise ValueError(f"reliability.method must be one of {SCORE_METHODS}; got {self.method!r}")
        if not (math.isfinite(self.saturate) and self.saturate >= 0):
            raise ValueError(f"reliability.saturate must be 0 (off) or a positive score; got {self.saturate}")
        if not (math.isfinite(self.view_balance) and self.view_balance >= 0):
            raise ValueError(f"reliability.view_balance must be 0 (off) or a positive power; got {self.view_balance}")
        if not (math.isfinite(self.relocation) and self.relocation >= 0):
            raise ValueError(f"reliability.relocation must be 0 (off) or a positive weight; got {self.relocation}")
        if not (math.isfinite(self.land_px) and self.land_px > 0):
            raise ValueError(f"reliability.land_px must be a positive number of pixels; got {self.land_px}")
        for name in ("disocclusion_px", "footprint_px", "transparency_px", "outside_px", "hole_px"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"reliability.{name} must be a positive number of pixels; got {v}")
        if not (math.isfinite(self.contrast_min) and self.contrast_min > 0):
            raise ValueError(f"reliability.contrast_min must be a positive colour range; got {self.contrast_min}")
        if not 0.0 <= self.min_coverage <= 1.0:
            raise ValueError(f"reliability.min_coverage must be in [0, 1]; got {self.min_coverage}")
        if not 0.0 <= self.alpha_low < self.alpha_high <= 1.0:
            raise ValueError(
                f"reliability alpha range must satisfy 0 <= alpha_low < alpha_high <= 1; got "
                f"({self.alpha_low}, {self.alpha_high})"
            )

    def thresholds(self) -> np.ndarray:
        return np.array([self.disocclusion_px, self.footprint_px, self.transparency_px, self.outside_px])


@numba.njit(parallel=True, fastmath=True, cache=True, error_model="numpy", boundscheck=False)
def _terms_kernel(disp, front, alpha, colour, has_colour, inv_cmin, weight, shifts, inv_th, a_lo, a_hi,
                  hole_px, min_cov, want_terms, score, terms, cov, dmax, best):  # fmt: skip  # pragma: no cover
    """disp, front, alpha, weight (contrast weight in [0, 1]) [H, W] float32; shifts [V, 2] float32; inv_th [4]
    (1 / thresholds) → score [V, H, W];
    terms [4, V, H, W] when ``want_terms`` is 1, [1, V, H, W] holding the largest term when it is 2 (else a
    dummy); cov, dmax [V, H, W] float32 scratch.

    One job per view: its forward splat writes only its own scratch planes, so the views run in parallel
    without write races.
    """
    V = shifts.shape[0]
    H, W = disp.shape
    zero = np.float32(0.0)
    one = np.float32(1.0)
    wmax = np.float32(W - 1)
    hmax = np.float32(H - 1)
    for v in numba.prange(V):
        dc, dr = shifts[v, 0], shifts[v, 1]
        mag = np.float32(math.sqrt(dc * dc + dr * dr))
        c, m, sc = cov[v], dmax[v], score[v]
        if mag == zero:
            sc[:] = zero
            if want_terms == 1:
                terms[:, v] = zero
            elif want_terms == 2:
                terms[0, v] = zero
            continue
        c[:] = zero
        m[:] = -np.inf
        src = best[v]
        # forward splat: the reference pixel (x, y) shows a surface that lands at (x − d·Δcol, y − d·Δrow)
        for y in range(H):
            for x in range(W):
                d = disp[y, x]
                tx = np.float32(x) - d * dc
                ty = np.float32(y) - d * dr
                fx0 = math.floor(tx)
                fy0 = math.floor(ty)
                fx = tx - fx0
                fy = ty - fy0
                x0 = int(fx0)
                y0 = int(fy0)
                for j in range(2):
                    yy = y0 + j
                    if yy < 0 or yy >= H:
                        continue
                    wy = fy if j else one - fy
                    for i in range(2):
                        xx = x0 + i
                        if xx < 0 or xx >= W:
                            continue
                        w = wy * (fx if i else one - fx)
                        c[yy, xx] += w
                        if w > zero and d > m[yy, xx]:
                            m[yy, xx] = d
                            src[yy, xx] = y * W + x
        # gather: what the backward warp reads at every target pixel
        for y in range(H):
            for x in range(W):
                d = disp[y, x]
                sx = np.float32(x) + d * dc
                sy = np.float32(y) + d * dr
                outside = max(zero, -sx, sx - wmax, -sy, sy - hmax)
                cx = min(max(sx, zero), wmax)
                cy = min(max(sy, zero), hmax)
                x0 = min(int(cx), W - 2) if W > 1 else 0
                y0 = min(int(cy), H - 2) if H > 1 else 0
                x1 = min(x0 + 1, W - 1)
                y1 = min(y0 + 1, H - 1)
                a00, a01, a10, a11 = disp[y0, x0], disp[y0, x1], disp[y1, x0], disp[y1, x1]
                foot = (max(a00, a01, a10, a11) - min(a00, a01, a10, a11)) * mag
                nx = int(cx + np.float32(0.5))
                ny = int(cy + np.float32(0.5))
                a = alpha[ny, nx]
                tr = zero
                if a > a_lo and a < a_hi:
                    tr = abs(front[ny, nx] - disp[ny, nx]) * mag
                dis = zero
                wd = weight[ny, nx]
                if c[y, x] < min_cov:
                    dis = hole_px
                elif m[y, x] > d:
                    dis = (m[y, x] - d) * mag
                    # the error is the colour of the nearer surface that lands here against the colour read
                    if has_colour:
                        k = src[y, x]
                        ky = k // W
                        kx = k - ky * W
                        wd = min(one, colour_gap(colour, ky, kx, ny, nx) * inv_cmin)
                ws = weight[ny, nx]
                rest = max(foot * inv_th[1], tr * inv_th[2], outside * inv_th[3])
                sc[y, x] = max(dis * inv_th[0] * wd, rest * ws)
                if want_terms == 1:
                    terms[0, v, y, x] = dis
                    terms[1, v, y, x] = foot
                    terms[2, v, y, x] = tr
                    terms[3, v, y, x] = outside
                elif want_terms == 2:  # the largest alone (the predicted error's misplacement)
                    terms[0, v, y, x] = max(dis, foot, tr, outside)


@numba.njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
def _contrast_kernel(colour, inv_cmin, out):  # pragma: no cover - compiled
    """colour ``[C, H, W]`` → out ``[H, W]``: the largest channel range over each 3×3 neighbourhood (clipped at the
    border) times ``inv_cmin``, capped at 1."""
    C, H, W = colour.shape
    for y in numba.prange(H):
        y0, y1 = max(0, y - 1), min(H, y + 2)
        for x in range(W):
            x0, x1 = max(0, x - 1), min(W, x + 2)
            r = np.float32(0.0)
            for c in range(C):
                lo = colour[c, y0, x0]
                hi = lo
                for yy in range(y0, y1):
                    for xx in range(x0, x1):
                        v = colour[c, yy, xx]
                        lo = min(lo, v)
                        hi = max(hi, v)
                r = max(r, hi - lo)
            out[y, x] = min(np.float32(1.0), r * inv_cmin)


def contrast_weight(colour: torch.Tensor | None, contrast_min: float, shape: tuple[int, int]) -> np.ndarray:
    """``[H, W]``: the largest channel range over each pixel's 3×3 neighbourhood / ``contrast_min``, capped at 1
    (all ones without a colour image). One compiled pass in numpy (torch's pooling wakes its thread pool twice)."""
    if colour is None:
        return np.ones(shape, np.float32)
    c = np.ascontiguousarray(colour.detach().reshape(-1, *shape).to("cpu", torch.float32).numpy())
    out = np.empty(shape, np.float32)
    _contrast_kernel(c, np.float32(1.0 / contrast_min), out)
    return out


def _run(
    disparity, grid, front_disparity, alpha, colour, settings, want_terms, ref_index=None, views=None, warped=None
):
    s = settings or ReliabilitySettings()
    d = disparity.detach().reshape(disparity.shape[-2:]).to("cpu", torch.float32).contiguous().numpy()
    H, W = d.shape
    f = d if front_disparity is None else front_disparity.detach().reshape(H, W).to("cpu", torch.float32).numpy()
    a = np.zeros_like(d) if alpha is None else alpha.detach().reshape(H, W).to("cpu", torch.float32).numpy()
    f, a = np.ascontiguousarray(f), np.ascontiguousarray(a)
    shifts = view_offsets(grid, ref_index, dtype=torch.float32).numpy()
    if views is not None:
        shifts = np.ascontiguousarray(shifts[np.asarray(list(views), dtype=np.int64)])
    V = shifts.shape[0]
    weight = contrast_weight(colour, s.contrast_min, (H, W))
    col = np.zeros((3, 1, 1), np.float32) if colour is None else np.ascontiguousarray(
        colour.detach().reshape(-1, H, W).to("cpu", torch.float32).numpy())  # fmt: skip
    if not want_terms and s.method == "gather" and min(H, W) >= 2:  # ("auto" here: the calibrated splat)
        lf = None if warped is None or colour is None else np.ascontiguousarray(
            warped.detach().to("cpu", torch.float32).numpy())  # fmt: skip
        return torch.from_numpy(gather_score(d, f, a, None if colour is None else col, weight, shifts, s, lf)), None
    score = np.empty((V, H, W), np.float32)
    mode = 2 if want_terms == "max" else int(bool(want_terms))
    terms = np.empty({0: (4, 1, 1, 1), 1: (4, V, H, W), 2: (1, V, H, W)}[mode], np.float32)
    cov = np.empty((V, H, W), np.float32)
    dmax = np.empty((V, H, W), np.float32)
    inv_th = (1.0 / s.thresholds()).astype(np.float32)
    f32 = np.float32
    best = np.empty((V, H, W), np.int32)
    _terms_kernel(d, f, a, col, colour is not None, np.float32(1.0 / s.contrast_min), weight,
                  shifts, inv_th, f32(s.alpha_low), f32(s.alpha_high), f32(s.hole_px), f32(s.min_coverage),
                  mode, score, terms, cov, dmax, best)  # fmt: skip
    return torch.from_numpy(score), torch.from_numpy(terms) if want_terms else None


def score_settings(settings: ReliabilitySettings | None, ranking_only: bool) -> ReliabilitySettings:
    """``settings`` with ``method="auto"`` resolved: the gather score when ``ranking_only`` (a re-cast budget
    takes the highest scores, whatever their scale), else the calibrated splat. A score that is thresholded
    (not ``ranking_only``) is never view-balanced: its units must stay those of the thresholds."""
    s = settings or ReliabilitySettings()
    if not ranking_only and s.view_balance:
        s = replace(s, view_balance=0.0)
    if s.method != "auto":
        return s
    return replace(s, method="gather" if ranking_only else "splat")


def reliability_terms(
    disparity: torch.Tensor,
    grid: tuple[int, int],
    front_disparity: torch.Tensor | None = None,
    alpha: torch.Tensor | None = None,
    settings: ReliabilitySettings | None = None,
) -> torch.Tensor:
    """The four terms of the module docstring for every view, in pixels (not divided by the thresholds).

    Args:
        disparity: ``[1, H, W]`` (or ``[H, W]``) the disparity the warp uses, pixels per grid step.
        grid: ``(rows, cols)``; the reference view is ``(rows // 2, cols // 2)``.
        front_disparity: the same for the ray's front (e.g. the ``first_hit`` heuristic); ``None``: no
            transparency term.
        alpha: ``[1, H, W]`` accumulated opacity of the reference rays; ``None``: no transparency term.

    Returns:
        ``[4, V, H, W]`` float32 on the CPU, in :data:`TERMS` order.
    """
    return _run(disparity, grid, front_disparity, alpha, None, settings, True)[1]


def reliability_score(
    disparity: torch.Tensor,
    grid: tuple[int, int],
    front_disparity: torch.Tensor | None = None,
    alpha: torch.Tensor | None = None,
    settings: ReliabilitySettings | None = None,
    colour: torch.Tensor | None = None,
    *,
    ref_index: tuple[int, int] | None = None,
    views=None,
    warped: torch.Tensor | None = None,
) -> torch.Tensor:
    """``[V, H, W]`` float32 (CPU): the largest term over its threshold, times the contrast weight of the read;
    ≥ 1 is as unreliable as a threshold says, 0 on the reference view. Arguments as :func:`reliability_terms`
    (computed in the same pass, without storing the terms); ``colour``: the reference view ``[3, H, W]`` (``None``:
    no contrast weighting); ``ref_index``: the reference's ``(row, col)`` (default the grid's); ``views``: score
    only these views (``V`` = their number, in that order); ``warped``: the warp's light field ``[V, 3, H, W]`` of
    those views (the gather's relocation compares the colour it shows with the landing surface's; ``None``: the
    plain read's, read again)."""
    return _run(disparity, grid, front_disparity, alpha, colour, settings, False, ref_index, views, warped)[0]


def reliability_score_and_terms(
    disparity: torch.Tensor,
    grid: tuple[int, int],
    front_disparity: torch.Tensor | None = None,
    alpha: torch.Tensor | None = None,
    settings: ReliabilitySettings | None = None,
    colour: torch.Tensor | None = None,
    *,
    ref_index: tuple[int, int] | None = None,
    views=None,
    largest_only: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`reliability_score` and :func:`reliability_terms` from one pass (the learned mask's features, the
    predicted error): ``(score [V, H, W], terms [4, V, H, W])``, float32 on the CPU; the terms in pixels, as there;
    ``ref_index`` and ``views`` as in :func:`reliability_score`; ``largest_only``: ``terms`` is ``[1, V, H, W]``, the
    largest of the four (a quarter of the memory)."""
    want = "max" if largest_only else True
    return _run(disparity, grid, front_disparity, alpha, colour, settings, want, ref_index, views)
