"""The check: every light field's error against the exact one, measured from a few thousand exact rays.

The cheap prediction (:mod:`lfnet.synthesis.predicted_error`) ranks the pixels well but its level depends on the
scene. The check measures instead: it ray-casts a sample of the warped pixels exactly, with the synthesis' own
render settings (:func:`lfnet.render.render_rays`: each pixel equals the full render's), and estimates what
``metrics.json`` reports, the mean over the non-reference views of each view's PSNR.

**The proposal.** Per view, pixels are drawn from a mixture over ``F × F`` blocks (``F`` such that a view has about
:data:`PROPOSAL_SIDE` blocks on its short side), uniform inside a block over the pixels still warped:

* :data:`SHARES` ``["uniform"]`` uniform over the view's warped pixels (so that no weight can blow up);
* ``["predicted"]`` ∝ the predicted raw error of the block (:func:`lfnet.synthesis.predicted_error.predicted_pixels`
  at the block resolution, one 3 × 3 block dilation for the coarse disparity);
* ``["band"]`` ∝ the blocks whose reads are misplaced by ≥ :data:`BAND_PX` pixels (the warped depth
  discontinuities and disocclusions, whatever the colour contrast there), dilated the same way.

Pixels already re-cast, and the reference views, are exact: never drawn, counted with error 0.

**The estimator.** For a view of ``N`` pixels with draws ``i`` at probability ``q_i`` (within the view) and squared
error ``e_i`` (the mean over the three channels of the float colour against the exact one: PSNR's colour space,
:func:`lfnet.metrics.psnr`), the view's MSE is estimated by Horvitz–Thompson, ``μ̂ = mean_i e_i / (N q_i)``,
unbiased however wrong the proposal is. A view's PSNR is ``−10 log10 μ``: the log of a skewed mean of a few dozen
draws is biased low, so its bias and spread are measured by a **bootstrap of the pooled draws** (every view's draws,
each over the mean of its view's other draws: the views share one proposal, and the pool sees the rare large
errors that one view's draws mostly miss), resampled at each view's draw count. The mean over the views (drawn
independently: stratified) has the views' variances over ``V²``; the 95 % interval is the normal one around it,
widened by :data:`CORRECTION_SHARE` of the mean correction (the correction is estimated too).

**Batches.** A first batch spreads :data:`FIRST_BATCH` rays evenly over the views; each next batch of
:data:`NEXT_BATCH` rays goes to the views by Neyman allocation (∝ each view's relative spread), until the interval's
half-width is at most :data:`HALF_WIDTH_DB` or the ray budget ``check_rays`` is spent.

**Per view.** The prediction's per-view MSEs are rescaled by one factor for the scene (the sampled MSEs' sum over
the predicted ones' sum), and each view's sampled log-MSE is shrunk towards its rescaled prediction by empirical
Bayes (the prior variance: the spread of the sampled logs around the rescaled ones less their sampling variance).

The check describes the light field as returned: its drawn rays are not written into it. Its time (``ms``) is not a
stage of the synthesis' ``total``. DESIGN §8: ``timings.json["check"]``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np
import torch

from lfnet.synthesis.predicted_error import PSNR_CAP

__all__ = [
    "CHECK_RAYS_FORMS",
    "DEFAULT_CHECK_RAYS",
    "ErrorCheck",
    "Proposal",
    "build_proposal",
    "check_light_field",
    "estimate_views",
    "parse_check_rays",
]

#: the default ray budget of one check (``check_rays``); measured in docs/benchmarks.md ("The check")
DEFAULT_CHECK_RAYS = 4096
#: stop drawing once the interval's half-width is at most this (dB)
HALF_WIDTH_DB = 0.5
#: rays of the first batch (spread evenly over the views) and of each further one
FIRST_BATCH = 1024
NEXT_BATCH = 1024
#: the pooled bootstrap's resamples (the log's bias and spread per view)
BOOTSTRAP = 400
#: a pooled draw over its view's other draws is capped at this many times its view's draw count
LOO_CAP = 4.0
#: the share of the mean log-bias correction added to the interval's half-width
CORRECTION_SHARE = 0.5
#: never stop before this many rays (the estimate's log-bias falls as the draws per view grow)
MIN_RAYS = 2048
#: the share of draws uniform over a view's warped pixels (so that no weight exceeds 1 / share times the error)
UNIFORM_SHARE = 0.5
#: the weight's floor beside the residual (squared colour): the resampling error every warped pixel has
FINE_FLOOR = 2e-5
#: the weight of the synthesised view's own squared colour step beside the residual
EDGE_WEIGHT = 0.3
#: the resampling term's weight on the squared second difference of the colour at the read (a bilinear read errs
#: by at most a quarter of it: 1/16 in squares)
INTERP_WEIGHT = 0.25
#: the nearer-surface levels the residual tries between a reference's smallest and largest disparity
LEVELS = 4
#: the block masses sum the residual over every this-many-th pixel in each direction
BLOCK_STRIDE = 3
#: the proposal's blocks: about this many on a view's short side
PROPOSAL_SIDE = 32
#: the normal quantile of a two-sided 95 % interval
Z95 = 1.959963984540054
_DB = 10.0 / math.log(10.0)
CHECK_RAYS_FORMS = "a non-negative integer (a ray budget; 0: no check)"


def parse_check_rays(value) -> int:
    """``check_rays``: a non-negative integer.

    >>> parse_check_rays("1536"), parse_check_rays(0), parse_check_rays(None)
    (1536, 0, 0)

    Raises:
        ValueError: a negative number, a fraction or another string, in one line.
    """
    if value is None or value is False:
        return 0
    if isinstance(value, str):
        v = value.strip().replace("_", "").replace(",", "")
        if not v.lstrip("+").isdigit():
            raise ValueError(f"check_rays must be {CHECK_RAYS_FORMS}; got {value!r}")
        value = int(v)
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"check_rays must be {CHECK_RAYS_FORMS}; got {value!r}")
    return value


@dataclass
class ErrorCheck:
    """``timings.json["check"]`` (DESIGN §8): the estimated mean PSNR over the non-reference views and its interval.

    ``view_mse`` / ``view_var`` (per view, ``nan`` where exact) and the draws (``flat`` pixel indices, their
    within-view probability ``q``, squared error ``err``, exact colour ``rgb`` and the proposal's ``weight``) stay
    out of :meth:`to_dict`;
    the planner's rounds use them."""

    psnr: float | None
    low: float | None
    high: float | None
    rays: int
    ms: float
    method: str
    per_view: list
    proposal: str
    confidence: float = 0.95
    batches: int = 0
    per_view_sampled: list = field(default_factory=list)
    per_view_rescaled: list = field(default_factory=list)
    scale: float | None = None
    reason: str | None = None
    view_mse: np.ndarray | None = field(default=None, repr=False)
    view_var: np.ndarray | None = field(default=None, repr=False)
    flat: np.ndarray | None = field(default=None, repr=False)
    q: np.ndarray | None = field(default=None, repr=False)
    err: np.ndarray | None = field(default=None, repr=False)
    rgb: torch.Tensor | None = field(default=None, repr=False)
    weight: np.ndarray | None = field(default=None, repr=False)

    @property
    def half_width(self) -> float | None:
        return None if self.low is None else 0.5 * (self.high - self.low)

    def to_dict(self) -> dict:
        out = {"psnr": self.psnr, "low": self.low, "high": self.high, "confidence": self.confidence,
               "rays": self.rays, "ms": self.ms, "method": self.method, "per_view": self.per_view,
               "proposal": self.proposal, "batches": self.batches, "per_view_sampled": self.per_view_sampled,
               "per_view_rescaled": self.per_view_rescaled, "scale": self.scale,
               "describes": "the light field as returned (the drawn rays are not written into it)"}  # fmt: skip
        if self.reason:
            out["reason"] = self.reason
        return out

    def text(self) -> str:
        """The console line: ``checked against 1,536 exact rays: PSNR 35.9 dB (95 %: 35.5–36.3), 11 ms``."""
        if self.method == "exact":
            return f"checked: exact ({self.reason})"
        if self.psnr is None:
            return f"checked against {self.rays:,} exact rays: n/a ({self.reason})"
        return (f"checked against {self.rays:,} exact rays: PSNR {self.psnr:.1f} dB "
                f"(95 %: {self.low:.1f}–{self.high:.1f}), {self.ms:.0f} ms")  # fmt: skip


@dataclass
class Proposal:
    """Where the check draws: per view, a probability per block over the pixels still warped.

    Attributes:
        factor: the block side ``F`` in pixels; blocks: ``(hb, wb)``.
        prob: ``[V, hb·wb]`` float64, each free view's row summing to 1 (0 rows for exact views).
        free: ``[V, hb·wb]`` int64, the warped (not re-cast) pixels of each block.
        raw: ``[V]`` the mean residual per view (the rescaled per-view PSNR's level without a prediction).
        name: what it mixes (``timings.json["check"]["proposal"]``).
        colour, disp, ref_of, shifts: the references' maps, each view's reference and offset (the residual's input).
    """

    factor: int
    blocks: tuple[int, int]
    prob: np.ndarray
    free: np.ndarray
    raw: np.ndarray
    name: str
    colour: np.ndarray = field(repr=False, default=None)
    disp: np.ndarray = field(repr=False, default=None)
    ref_of: np.ndarray = field(repr=False, default=None)
    shifts: np.ndarray = field(repr=False, default=None)
    lo: np.ndarray = field(repr=False, default=None)
    hi: np.ndarray = field(repr=False, default=None)
    lf: np.ndarray = field(repr=False, default=None)


def proposal_factor(height: int, width: int) -> int:
    return max(1, int(round(min(height, width) / PROPOSAL_SIDE)))


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _read(img, c, x, y):  # pragma: no cover - compiled
    """Bilinear read of channel ``c`` of ``img [C, H, W]`` at ``(x, y)``, clamped to the image."""
    H, W = img.shape[1], img.shape[2]
    x = min(max(x, 0.0), W - 1.0)
    y = min(max(y, 0.0), H - 1.0)
    x0, y0 = min(int(x), max(W - 2, 0)), min(int(y), max(H - 2, 0))
    x1, y1 = min(x0 + 1, W - 1), min(y0 + 1, H - 1)
    fx, fy = x - x0, y - y0
    top = img[c, y0, x0] * (1.0 - fx) + img[c, y0, x1] * fx
    bot = img[c, y1, x0] * (1.0 - fx) + img[c, y1, x1] * fx
    return top * (1.0 - fy) + bot * fy


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _colour_step(colour, k, xa, ya, xb, yb):  # pragma: no cover - compiled
    C = colour.shape[1]
    e = 0.0
    for c in range(C):
        a = _read(colour[k], c, xa, ya) - _read(colour[k], c, xb, yb)
        e += a * a
    return e / C


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _residual(colour, disp, lo, hi, k, dc, dr, x, y):  # pragma: no cover - compiled
    """How wrong the backward warp's read at target pixel ``(x, y)`` of a view at offset ``(dc, dr)`` from
    reference ``k`` may be: the largest squared colour step (mean over channels) between its read
    ``s0 = t + d(t)·Δ`` and the read of another surface that belongs at ``t``: one refinement step's
    ``t + d(s0)·Δ`` (the read crossed a depth discontinuity: a disocclusion, or it left the image), or a nearer
    surface ``t + δ·Δ`` for :data:`LEVELS` disparities ``δ`` above ``d(t)`` in the reference's range
    ``[lo, hi]`` whose own disparity there is ``δ`` (it lands on ``t`` and hides what the warp read); a read
    clamped to the border by ``o`` pixels also counts the colour steps over ``o`` around where it was clamped, and
    every read its resampling error (:data:`INTERP_WEIGHT` times the colour's squared second difference there)."""
    d0 = disp[k, 0, y, x]
    x0, y0 = x + d0 * dc, y + d0 * dr
    d1 = _read(disp[k], 0, x0, y0)
    e = _colour_step(colour, k, x0, y0, x + d1 * dc, y + d1 * dr)
    C = colour.shape[1]
    H, W = disp.shape[2], disp.shape[3]
    xi, yi = min(max(int(x0 + 0.5), 1), W - 2), min(max(int(y0 + 0.5), 1), H - 2)
    curv = 0.0  # resampling: a bilinear read errs by up to a quarter of the colour's second difference
    for c in range(C):
        m = 2.0 * colour[k, c, yi, xi]
        cx = colour[k, c, yi, xi - 1] - m + colour[k, c, yi, xi + 1]
        cy = colour[k, c, yi - 1, xi] - m + colour[k, c, yi + 1, xi]
        curv += cx * cx + cy * cy
    e = max(e, INTERP_WEIGHT * curv / C)
    out = max(-x0, x0 - (W - 1), -y0, y0 - (H - 1))
    if out > 0.5:  # clamped to the border: what lies beyond varies as the border does over that distance
        xc, yc = min(max(x0, 0.0), W - 1.0), min(max(y0, 0.0), H - 1.0)
        e = max(
            e,
            _colour_step(colour, k, xc, yc, xc + out, yc),
            _colour_step(colour, k, xc, yc, xc - out, yc),
            _colour_step(colour, k, xc, yc, xc, yc + out),
            _colour_step(colour, k, xc, yc, xc, yc - out),
        )
    mag = math.sqrt(dc * dc + dr * dr)
    step = (hi[k] - lo[k]) / LEVELS
    tol = 0.5 * step + 0.5 / max(mag, 1e-6)
    for j in range(1, LEVELS + 1):
        dj = lo[k] + step * j
        if dj <= d0 + tol:
            continue
        xj, yj = x + dj * dc, y + dj * dr
        if abs(_read(disp[k], 0, xj, yj) - dj) <= tol:
            e = max(e, _colour_step(colour, k, x0, y0, xj, yj))
    return e


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _edge(lf, v, x, y):  # pragma: no cover - compiled
    """The synthesised view's squared colour step at ``(x, y)``: the largest to a 4-neighbour, mean over channels
    (what the warp gets wrong sits on edges: misplaced by a fraction of a pixel, or shaded for another view)."""
    C, H, W = lf.shape[1], lf.shape[2], lf.shape[3]
    xa, xb, ya, yb = max(x - 1, 0), min(x + 1, W - 1), max(y - 1, 0), min(y + 1, H - 1)
    g = 0.0
    for c in range(C):
        a = lf[v, c, y, x]
        g += max(
            (a - lf[v, c, y, xa]) ** 2,
            (a - lf[v, c, y, xb]) ** 2,
            (a - lf[v, c, ya, x]) ** 2,
            (a - lf[v, c, yb, x]) ** 2,
        )
    return g / C


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _near_edge(lf, v, x, y):  # pragma: no cover - compiled
    """The block masses' cheap weight: the synthesised view's largest squared colour step from ``(x, y)`` to the
    pixels 1 and 2 away (the band where the warp misplaces an edge lies beside the edge it drew)."""
    C, H, W = lf.shape[1], lf.shape[2], lf.shape[3]
    g = 0.0
    for r in (1, 2):
        xa, xb, ya, yb = max(x - r, 0), min(x + r, W - 1), max(y - r, 0), min(y + r, H - 1)
        for c in range(C):
            a = lf[v, c, y, x]
            g = max(
                g,
                (a - lf[v, c, y, xa]) ** 2,
                (a - lf[v, c, y, xb]) ** 2,
                (a - lf[v, c, ya, x]) ** 2,
                (a - lf[v, c, yb, x]) ** 2,
            )
    return g


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _weight(lf, colour, disp, lo, hi, v, k, dc, dr, x, y):  # pragma: no cover - compiled
    return _residual(colour, disp, lo, hi, k, dc, dr, x, y) + EDGE_WEIGHT * _edge(lf, v, x, y) + FINE_FLOOR


@numba.njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
def _block_mass(lf, colour, disp, lo, hi, ref_of, shifts, mask, factor, stride, out):  # pragma: no cover - compiled
    """``out [V, hb, wb]``: per block, the residual (plus the floor) summed over every ``stride``-th warped pixel
    in each direction; views with ``ref_of < 0`` are left at 0."""
    V, hb, wb = out.shape
    H, W = disp.shape[2], disp.shape[3]
    for j in numba.prange(V * hb):
        v, by = j // hb, j % hb
        k = ref_of[v]
        if k < 0:
            continue
        dc, dr = shifts[v, 0], shifts[v, 1]
        for bx in range(wb):
            m = 0.0
            for y in range(by * factor + (stride - 1) // 2, min((by + 1) * factor, H), stride):
                for x in range(bx * factor + (stride - 1) // 2, min((bx + 1) * factor, W), stride):
                    if mask.shape[0] and mask[v, y * W + x]:
                        continue
                    m += _residual(colour, disp, lo, hi, k, dc, dr, x, y) + FINE_FLOOR
            out[v, by, bx] = m


def _reference_maps(res, camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(colour [R, 3, H, W], disparity [R, 1, H, W], ref_of [V], shifts [V, 2])``: the references' colour and
    disparity, each view's nearest reference (−1 for the references) and its offset from it."""
    from lfnet.lightfield import view_offsets
    from lfnet.synthesis.disparity import zbuffer_to_disparity
    from lfnet.synthesis.references import nearest_references

    rows, cols = camera.grid
    V = rows * cols
    views = list(res.reference_views) or [camera.reference_view]
    if len(views) == 1:
        colour, disp = res.reference[None], res.disparity[None]
        near = [0] * V
    else:
        ref = res.reference_render
        colour = ref.rgb
        disp = torch.stack([zbuffer_to_disparity(ref.depth[res.settings.heuristic][k], camera).to(torch.float32)
                            for k in range(len(views))])  # fmt: skip
        near = [p[0][0] for p in nearest_references(camera.grid, tuple(views))]
    shifts = np.zeros((V, 2), np.float32)
    ref_of = np.asarray(near, np.int64)
    for k, view in enumerate(views):
        off = view_offsets(camera.grid, (view // cols, view % cols)).numpy()
        shifts[ref_of == k] = off[ref_of == k]
    ref_of[views] = -1
    as_np = lambda t: np.ascontiguousarray(t.detach().to("cpu", torch.float32).numpy())  # noqa: E731
    return as_np(colour), as_np(disp), ref_of, shifts


def _block_ids(height: int, width: int, factor: int) -> np.ndarray:
    """``[H·W]`` the block of every pixel (row-major blocks of ``F × F``)."""
    wb = -(-width // factor)
    y, x = np.divmod(np.arange(height * width), width)
    return (y // factor) * wb + x // factor


def build_proposal(res, camera, recast_mask: np.ndarray | None, exact_views) -> Proposal:
    """The check's proposal (module docstring) for the synthesis ``res``: ``recast_mask [V, H·W]`` bool (or
    ``None``) the re-cast pixels, ``exact_views`` the views never drawn."""
    V, H, W = camera.n_views, camera.height, camera.width
    f = proposal_factor(H, W)
    hb, wb = -(-H // f), -(-W // f)
    nb = hb * wb
    size = np.bincount(_block_ids(H, W, f), minlength=nb).astype(np.int64)
    free = np.tile(size, (V, 1))
    if recast_mask is not None:
        v, p = np.nonzero(recast_mask)
        free -= np.bincount(v * nb + _block_ids(H, W, f)[p], minlength=V * nb).reshape(V, nb)
    exact = sorted({int(x) for x in exact_views})
    free[exact] = 0
    colour, disp, ref_of, shifts = _reference_maps(res, camera)
    ref_of[exact] = -1
    mass = np.zeros((V, hb, wb), np.float64)
    mask = recast_mask if recast_mask is not None else np.zeros((0, 0), bool)
    lo, hi = disp.reshape(len(disp), -1).min(axis=1), disp.reshape(len(disp), -1).max(axis=1)
    lf = np.ascontiguousarray(res.lightfield.detach().to("cpu", torch.float32).numpy())
    _block_mass(lf, colour, disp, lo, hi, ref_of, shifts, mask, f, max(1, min(BLOCK_STRIDE, f)), mass)
    mass = mass.reshape(V, nb) * (free > 0)
    total = mass.sum(axis=1, keepdims=True)
    fallback = free / np.maximum(free.sum(axis=1, keepdims=True), 1)
    prob = np.where(total > 0, mass / np.maximum(total, 1e-300), fallback)
    name = (f"{UNIFORM_SHARE:g} uniform + {1 - UNIFORM_SHARE:g} by the warp's fixed-point residual "
            f"({f}×{f} blocks, then per pixel)")  # fmt: skip
    return Proposal(f, (hb, wb), prob, free, mass.sum(axis=1) / np.maximum(free.sum(axis=1), 1), name, colour,
                    disp, ref_of, shifts, lo, hi, lf)  # fmt: skip


@numba.njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
def _fine_pick(
    lf, colour, disp, lo, hi, ref_of, shifts, mask, view, by, bx, factor, u, pick, pix, frac, weight
):  # pragma: no cover - compiled
    """Within each draw's block: the fine weight ``residual + floor`` of every warped pixel; where ``pick``, choose
    the pixel ∝ its weight with ``u``, else keep ``pix``; ``frac``: the pixel's weight over the block's sum."""
    H, W = disp.shape[2], disp.shape[3]
    for i in numba.prange(view.size):
        v = view[i]
        k = ref_of[v]
        dc, dr = shifts[v, 0], shifts[v, 1]
        y0, x0 = by[i] * factor, bx[i] * factor
        y1, x1 = min(y0 + factor, H), min(x0 + factor, W)
        n = (y1 - y0) * (x1 - x0)
        w = np.empty(n)
        total = 0.0
        for j in range(n):
            y, x = y0 + j // (x1 - x0), x0 + j % (x1 - x0)
            if mask.shape[0] and mask[v, y * W + x]:
                w[j] = 0.0
            else:
                w[j] = _weight(lf, colour, disp, lo, hi, v, k, dc, dr, x, y)
            total += w[j]
        if pick[i]:
            target, run = u[i] * total, 0.0
            for j in range(n):
                run += w[j]
                if run >= target and w[j] > 0.0:
                    pix[i] = (y0 + j // (x1 - x0)) * W + x0 + j % (x1 - x0)
                    break
        j = (pix[i] // W - y0) * (x1 - x0) + pix[i] % W - x0
        frac[i] = w[j] / total
        weight[i] = w[j]


def _inverse_cdf(prob: np.ndarray, view: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One block per draw: row ``view[i]`` of ``prob`` (each row summing to 1) at its quantile ``u[i]``."""
    cdf = np.cumsum(prob, axis=1)
    cdf /= np.maximum(cdf[:, -1:], 1e-300)
    cdf += np.arange(prob.shape[0])[:, None]  # row v spans (v, v + 1]: one search for every draw
    nb = prob.shape[1]
    b = np.searchsorted(cdf.ravel(), view + u, side="right") - view * nb
    return np.clip(b, 0, nb - 1)


def _draw(prop: Proposal, camera, counts: np.ndarray, recast_mask, rng):
    """``counts[v]`` pixels of each view from the proposal: ``(flat indices, within-view probability, the
    proposal's weight)``; a share
    :data:`UNIFORM_SHARE` of the draws uniform over the view's warped pixels, the rest by block ∝ the blocks'
    mass, then within the block ∝ the fine weight; the probability of each pixel is the mixture's."""
    H, W, f = camera.height, camera.width, prop.factor
    view = np.repeat(np.arange(counts.size), counts)
    if not view.size:
        return np.empty(0, np.int64), np.empty(0), np.empty(0)
    uni = rng.random(view.size) < UNIFORM_SHARE
    block = _inverse_cdf(prop.prob, view, rng.random(view.size))
    block[uni] = _inverse_cdf(prop.free.astype(np.float64), view[uni], rng.random(int(uni.sum())))
    pix = np.full(view.size, -1, np.int64)
    pix[uni] = _uniform_in_blocks(block[uni], view[uni], prop, camera, recast_mask, rng)
    by, bx = np.divmod(block, prop.blocks[1])
    frac, weight = np.zeros(view.size), np.zeros(view.size)
    mask = recast_mask if recast_mask is not None else np.zeros((0, 0), bool)
    _fine_pick(prop.lf, prop.colour, prop.disp, prop.lo, prop.hi, prop.ref_of, prop.shifts, mask, view, by, bx, f,
               rng.random(view.size), ~uni, pix, frac, weight)  # fmt: skip
    n_free = prop.free.sum(axis=1).astype(np.float64)
    q = UNIFORM_SHARE / n_free[view] + (1.0 - UNIFORM_SHARE) * prop.prob[view, block] * frac
    return view * H * W + pix, q, weight


def _uniform_in_blocks(b, view, prop: Proposal, camera, recast_mask, rng) -> np.ndarray:
    """A uniform warped pixel (index within its view) in each block ``b`` of view ``view``, by rejection."""
    H, W, f = camera.height, camera.width, prop.factor
    by, bx = np.divmod(b, prop.blocks[1])
    bh, bw = np.minimum(f, H - by * f), np.minimum(f, W - bx * f)
    pix = np.empty(b.size, np.int64)
    todo = np.arange(b.size)
    for _ in range(64):
        y = by[todo] * f + (rng.random(todo.size) * bh[todo]).astype(np.int64)
        x = bx[todo] * f + (rng.random(todo.size) * bw[todo]).astype(np.int64)
        pix[todo] = y * W + x
        if recast_mask is None:
            return pix
        todo = todo[recast_mask[view[todo], pix[todo]]]
        if not todo.size:
            return pix
    for i in todo:  # nearly all re-cast blocks: enumerate their warped pixels
        ys = np.arange(by[i] * f, by[i] * f + bh[i])
        xs = np.arange(bx[i] * f, bx[i] * f + bw[i])
        cand = (ys[:, None] * W + xs[None, :]).ravel()
        cand = cand[~recast_mask[view[i], cand]]
        pix[i] = cand[rng.integers(cand.size)]
    return pix


def estimate_views(view: np.ndarray, terms: np.ndarray, V: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per view from the draws' HT terms ``e / (N q)``: ``(μ̂, Var(μ̂), n)`` (``nan`` where a view has no draws)."""
    n = np.bincount(view, minlength=V).astype(np.float64)
    s1 = np.bincount(view, weights=terms, minlength=V)
    s2 = np.bincount(view, weights=terms * terms, minlength=V)
    with np.errstate(invalid="ignore", divide="ignore"):
        mu = s1 / n
        var_draw = np.maximum(s2 - n * mu * mu, 0.0) / np.maximum(n - 1, 1)
        var = var_draw / n
    return mu, var, n


def _view_psnr(mu: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per view: the delta-method PSNR ``−10 log10 μ`` corrected for the log's bias, and its variance (dB²); a view
    whose draws all matched exactly gets :data:`PSNR_CAP` with no variance."""
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(mu > 0, np.minimum(var / np.maximum(mu, 1e-300) ** 2, 1.0), 0.0)
        psnr = np.where(mu > 0, -_DB * (np.log(np.maximum(mu, 1e-300)) + 0.5 * rel), PSNR_CAP)
    return np.minimum(psnr, PSNR_CAP), _DB * _DB * rel


def _pooled_log_bias(view: np.ndarray, terms: np.ndarray, mu: np.ndarray, n: np.ndarray, rng,
                     rounds: int = BOOTSTRAP) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Per view: the bias and the variance of ``ln μ̂`` for a view of ``n_v`` draws, by a bootstrap of every view's
    draws pooled (each draw over the mean of its view's *other* draws, so a rare large error stays large): the
    views share one proposal, and the pool sees a tail that one view's few draws rarely do."""
    V = mu.size
    sums = np.bincount(view, weights=terms, minlength=V)
    nv = n[view]
    ok = (nv >= 2) & (mu[view] > 0)
    others = (sums[view] - terms) / np.maximum(nv - 1, 1)
    z = terms[ok] / np.maximum(others[ok], 1e-300)
    bias, var = np.zeros(V), np.zeros(V)
    if z.size < 8 or not np.isfinite(z).all():
        return bias, var
    # at most LOO_CAP times its view's draw count: one view's single freak draw (over a mean of nearly nothing)
    # must not set every view's correction (its own view's estimate keeps it, unbiased)
    z = np.minimum(z, LOO_CAP * nv[ok])
    level = np.log(z.mean())
    for m in np.unique(n[n >= 1]).astype(np.int64):
        draws = z[rng.integers(z.size, size=(rounds, m))].mean(axis=1)
        logs = np.log(np.maximum(draws, 1e-300))
        at = n == m
        bias[at], var[at] = logs.mean() - level, logs.var()
    return bias, var


def _allocate(total: int, weights: np.ndarray) -> np.ndarray:
    """``total`` draws over the views ∝ ``weights`` (largest remainders)."""
    w = np.maximum(weights, 0.0)
    if w.sum() <= 0:
        return np.zeros(w.size, np.int64)
    share = total * w / w.sum()
    n = np.floor(share).astype(np.int64)
    rest = total - int(n.sum())
    if rest > 0:
        n[np.argsort(-(share - n), kind="stable")[:rest]] += 1
    return n


def _predicted_view_mse(res, prop: Proposal) -> np.ndarray:
    """Per view, the prediction's MSE (``timings.json["predicted"]``'s per-view PSNR) or, without one, the proposal's
    raw error (a level to rescale)."""
    pred = getattr(res, "predicted", None)
    if pred is not None and pred.per_view:
        return np.array([np.nan if p is None else 10.0 ** (-p / 10.0) for p in pred.per_view])
    return prop.raw + 1e-8


def _per_view(psnr_s: np.ndarray, var_s: np.ndarray, mu: np.ndarray, pred_mse: np.ndarray, free: np.ndarray):
    """The rescaled prediction per view and the sampled logs shrunk towards it (module docstring)."""
    ok = free & np.isfinite(pred_mse) & (pred_mse > 0) & (mu > 0)
    if not ok.any():
        return None, None, psnr_s
    scale = float(np.sum(mu[ok]) / np.sum(pred_mse[ok]))
    rescaled = np.where(free, np.minimum(PSNR_CAP, -10.0 * np.log10(np.maximum(scale * pred_mse, 1e-12))), np.nan)
    resid = psnr_s[ok] - rescaled[ok]
    tau2 = max(float(np.var(resid)) - float(np.mean(var_s[ok])), 1e-6)
    w = (1.0 / tau2) / (1.0 / tau2 + 1.0 / np.maximum(var_s, 1e-9))
    shrunk = np.where(ok, rescaled + (psnr_s - rescaled) * (1.0 - w), psnr_s)
    return scale, rescaled, shrunk


def _json_list(values, free) -> list:
    return [float(x) if f and np.isfinite(x) else None for x, f in zip(values, free, strict=True)]


def check_light_field(res, volume, tf, camera, rays: int = DEFAULT_CHECK_RAYS, *, seed: int = 0, render=None,
                      backend: str = "auto", device=None,
                      half_width_db: float = HALF_WIDTH_DB) -> ErrorCheck:  # fmt: skip
    """Estimate the error of the synthesis ``res`` against the exact light field of ``camera`` (module docstring).

    Args:
        res: a :class:`lfnet.synthesis.result.SynthesisResult` (its ``lightfield``, re-cast pixels, reference
            views and, for the proposal, its reference cast and prediction).
        volume, tf, camera: the scene it was synthesised from.
        rays: the ray budget (``check_rays``).
        seed: the draws' random seed.
        render, backend, device: the render settings, backend and device of the exact rays (the synthesis' own).
        half_width_db: stop once the 95 % interval's half-width is at most this.
    """
    t0 = time.perf_counter()
    V, H, W = camera.n_views, camera.height, camera.width
    exact_views = sorted({int(v) for v in (res.reference_views or (camera.reference_view,))})
    recast_mask = None
    if res.recast_pixels is not None and res.recast_pixels.numel():
        recast_mask = np.zeros(V * H * W, bool)
        recast_mask[res.recast_pixels.cpu().numpy()] = True
        recast_mask = recast_mask.reshape(V, H * W)
    prop = build_proposal(res, camera, recast_mask, exact_views)
    free = prop.free.sum(axis=1) > 0  # views with a warped pixel
    if not free.any():
        why = "no warped pixel: every view is ray-cast"
        return ErrorCheck(None, None, None, 0, 1e3 * (time.perf_counter() - t0), "exact", [None] * V, prop.name,
                          reason=why)  # fmt: skip
    from lfnet.render import render_rays

    rng = np.random.default_rng(seed)
    lf = res.lightfield.detach().reshape(V, 3, H * W)
    N = float(H * W)
    flat, q, err, rgb, weight = [], [], [], [], []
    spent, batches = 0, 0
    counts = _allocate(min(rays, FIRST_BATCH), free.astype(np.float64))
    while True:
        f_b, q_b, w_b = _draw(prop, camera, counts, recast_mask, rng)
        cast = render_rays(volume, tf, camera, torch.from_numpy(f_b), settings=render, backend=backend, device=device)
        v, p = np.divmod(f_b, H * W)
        have = lf[torch.from_numpy(v), :, torch.from_numpy(p)].to("cpu", torch.float64)
        e = (have - cast.rgb.to("cpu", torch.float64)).pow(2).mean(dim=1).numpy()
        flat.append(f_b), q.append(q_b), err.append(e), rgb.append(cast.rgb.cpu()), weight.append(w_b)
        spent += f_b.size
        batches += 1
        view = np.concatenate(flat) // (H * W)
        terms = np.concatenate(err) / (N * np.concatenate(q))
        mu, var, n = estimate_views(view, terms, V)
        bias, log_var = _pooled_log_bias(view, terms, mu, n, rng, BOOTSTRAP if spent >= rays else BOOTSTRAP // 4)
        with np.errstate(invalid="ignore", divide="ignore"):
            psnr_v = np.where(mu > 0, -_DB * (np.log(np.maximum(mu, 1e-300)) - bias), PSNR_CAP)
        psnr_v = np.minimum(psnr_v, PSNR_CAP)
        var_v = np.where(mu > 0, _DB * _DB * log_var, 0.0)
        k = int(free.sum())
        # the normal half-width, widened by half the mean log-bias correction (the correction is estimated too:
        # from the pooled draws, whose tail is what few draws see least)
        half = Z95 * math.sqrt(float(np.nansum(var_v[free]))) / k + CORRECTION_SHARE * _DB * float(
            np.mean(np.abs(bias[free]))
        )
        left = rays - spent
        if (half <= half_width_db and spent >= min(rays, MIN_RAYS)) or left <= 0:
            break
        rel = np.where(free & (mu > 0), np.sqrt(np.maximum(var * n, 0.0)) / np.maximum(mu, 1e-300), 0.0)
        target = _allocate(spent + min(NEXT_BATCH, left), np.where(free, np.maximum(rel, 1e-3), 0.0))
        counts = np.maximum(target - n.astype(np.int64), 0)
        if counts.sum() == 0:
            counts = _allocate(min(NEXT_BATCH, left), free.astype(np.float64))
        counts = _allocate(min(NEXT_BATCH, left), counts.astype(np.float64))
    psnr = float(np.mean(psnr_v[free]))
    scale, rescaled, shrunk = _per_view(psnr_v, var_v, mu, _predicted_view_mse(res, prop), free)
    ms = 1e3 * (time.perf_counter() - t0)
    return ErrorCheck(
        psnr=psnr, low=psnr - half, high=psnr + half, rays=spent, ms=ms, method="sampled",
        per_view=_json_list(shrunk, free), proposal=prop.name, batches=batches,
        per_view_sampled=_json_list(psnr_v, free),
        per_view_rescaled=[] if rescaled is None else _json_list(rescaled, free), scale=scale,
        view_mse=np.where(free, mu, np.nan), view_var=np.where(free, var, np.nan), flat=np.concatenate(flat),
        q=np.concatenate(q), err=np.concatenate(err), rgb=torch.cat(rgb), weight=np.concatenate(weight),
    )  # fmt: skip
