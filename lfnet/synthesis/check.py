"""The check: every light field's error against the exact one, measured from a few thousand exact rays.

The cheap prediction (:mod:`lfnet.synthesis.predicted_error`) ranks the pixels well but its level depends on the
scene. The check measures instead: it ray-casts a sample of the warped pixels exactly, with the synthesis' own
render settings (:func:`lfnet.render.render_rays`: each pixel equals the full render's), and estimates what
``metrics.json`` reports, the mean over the non-reference views of each view's PSNR.

**The proposal** (:mod:`lfnet.synthesis.check_proposal`): per view, half of the draws uniform over the view's warped
pixels (so that no weight can blow up), half by block ∝ the block's summed weight and then per pixel ∝ its weight:
the warp's fixed-point residual, a nearer surface landing on the pixel, a read clamped at the border, the
resampling error at the read and the synthesised view's own edges, plus a floor. Pixels already re-cast, and the
reference views, are exact: never drawn, counted with error 0.

**The estimator.** For a view of ``N`` pixels with draws ``i`` at probability ``q_i`` (within the view) and squared
error ``e_i`` (the mean over the three channels of the float colour against the exact one: PSNR's colour space,
:func:`lfnet.metrics.psnr`), the view's MSE is estimated by Horvitz–Thompson, ``μ̂ = mean_i e_i / (N q_i)``,
unbiased however wrong the proposal is. A view's PSNR is ``−10 log10 μ``: the log of a skewed mean of a few dozen
draws is biased low, so its bias and spread are measured by a **bootstrap of the pooled draws** (every view's draws,
each over the mean of its view's other draws, capped at :data:`LOO_CAP` times the view's draw count: the views share
one proposal, and the pool sees the rare large errors that one view's draws mostly miss), resampled at each view's
draw count. The mean over the views (drawn
independently: stratified) has the views' variances over ``V²``; the 95 % interval is the normal one around it,
widened by :data:`CORRECTION_SHARE` of the mean correction (the correction is estimated too).

**Batches.** A first batch spreads :data:`FIRST_BATCH` rays evenly over the views; each next batch of
:data:`NEXT_BATCH` rays goes to the views by Neyman allocation (∝ each view's relative spread), until the interval's
half-width is at most :data:`HALF_WIDTH_DB` (after at least :data:`MIN_RAYS`) or the ray budget ``check_rays`` is
spent.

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

import numpy as np
import torch

from lfnet.synthesis.check_proposal import Proposal, build_proposal, draw
from lfnet.synthesis.predicted_error import PSNR_CAP

__all__ = [
    "CHECK_RAYS_FORMS",
    "DEFAULT_CHECK_RAYS",
    "ErrorCheck",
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
        f_b, q_b, w_b = draw(prop, camera, counts, recast_mask, rng)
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
