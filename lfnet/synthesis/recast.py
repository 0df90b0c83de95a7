"""Selective exact re-casting: ray-cast exactly the pixels the reliability score flags, keep the warp elsewhere.

The knob ``recast`` (``synthesise(..., recast=...)``, ``lfnet-synth recast=...``) trades speed for accuracy
continuously: ``0`` is the warp alone, a fraction ``f`` in (0, 1] re-casts the ``round(f · (V − 1) · H · W)``
non-reference pixels with the highest reliability score (:mod:`lfnet.synthesis.reliability`), so ``1.0`` ray-casts
every view, and ``"auto"`` re-casts every pixel whose score is ≥ 1 (a term at or over its threshold). The
*oracle* ranking (:func:`oracle_pixels`) uses the true error instead and bounds what any mask can reach.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from lfnet.render import render_rays
from lfnet.synthesis.threshold_select import select_above, select_largest

__all__ = ["RECAST_FORMS", "cast_pixels", "oracle_pixels", "parse_recast", "select_pixels", "write_pixels"]

RECAST_FORMS = "0 (off), a fraction of the non-reference pixels in (0, 1], or 'auto'"


def parse_recast(value) -> float | str:
    """``0.0`` (off), a fraction in (0, 1], or ``"auto"``.

    >>> parse_recast("0.05"), parse_recast(None), parse_recast("auto")
    (0.05, 0.0, 'auto')

    Raises:
        ValueError: anything else, in one line naming the accepted forms.
    """
    if value is None or value is False:
        return 0.0
    if isinstance(value, str):
        v = value.strip().lower()
        if v == "auto":
            return "auto"
        try:
            value = float(v)
        except ValueError:
            raise ValueError(f"recast must be {RECAST_FORMS}; got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"recast must be {RECAST_FORMS}; got {value!r}")
    f = float(value)
    if not (math.isfinite(f) and 0.0 <= f <= 1.0):
        raise ValueError(f"recast must be {RECAST_FORMS}; got {value!r}")
    return f


def _budget(recast: float, n_candidates: int) -> int:
    return min(n_candidates, int(round(recast * n_candidates)))


def select_pixels(score: torch.Tensor, recast: float | str, reference_view) -> torch.Tensor:
    """Flat indices ``v·H·W + y·W + x`` (int64, ascending) of the pixels to re-cast.

    A budget takes the ``k`` highest scores by a histogram threshold (:mod:`lfnet.synthesis.threshold_select`;
    ties at the ``k``-th value lowest index first, so the many exact-zero scores fill a budget in index order).

    Args:
        score: ``[V, H, W]`` reliability score (higher = less reliable).
        recast: a parsed :func:`parse_recast` value.
        reference_view: never re-cast (it is the ray-cast reference); a list of views with several references.
    """
    V, H, W = score.shape
    s = score.detach().reshape(V, H * W).to("cpu", torch.float32).contiguous().numpy()
    refs = sorted({int(r) for r in np.atleast_1d(np.asarray(reference_view)).tolist()})
    if recast == "auto":
        idx = select_above(s, 1.0, refs)
    else:
        k = _budget(float(recast), (V - len(refs)) * H * W)
        idx = select_largest(s, k, refs)
    return torch.from_numpy(idx)


def oracle_pixels(warped: torch.Tensor, truth: torch.Tensor, recast: float, reference_view: int) -> torch.Tensor:
    """The best any mask can do at a budget: the pixels with the largest true squared error (same form as
    :func:`select_pixels`). ``warped``, ``truth``: ``[V, 3, H, W]``."""
    err = (warped.float() - truth.float()).pow(2).sum(dim=1)  # [V, H, W]
    return select_pixels(err, float(recast), reference_view)


def write_pixels(lightfield: torch.Tensor, flat: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
    """Write ``rgb [N, 3]`` into ``lightfield [V, 3, H, W]`` (in place) at the flat pixel indices ``flat [N]``."""
    V, C, H, W = lightfield.shape
    v, p = flat // (H * W), flat % (H * W)
    lf = lightfield.view(V, C, H * W)
    lf[v, :, p] = rgb.to(lightfield)
    return lightfield


def cast_pixels(volume, tf, camera, flat: torch.Tensor, lightfield: torch.Tensor, cost: dict, **render_options):
    """Ray-cast the pixels ``flat`` exactly (:func:`lfnet.render.render_rays`) into ``lightfield`` (in place) and
    return their colours ``[N, 3]`` (``None`` when there are none). Records the cost model's counts in ``cost``:
    ``select_ms`` is the caller's; this adds ``prepare_ms``, ``march_ms``, ``rays`` and, with the numba backend,
    ``samples`` and ``bricks`` (totals over the rays) and ``samples_per_ray``."""
    cost["rays"] = int(flat.numel())
    if not flat.numel():
        return None
    t0 = time.perf_counter()
    rays = render_rays(volume, tf, camera, flat, **render_options)
    cost["prepare_ms"], cost["march_ms"] = rays.timings["prepare"], rays.timings["march"]
    cost["setup_ms"] = 1e3 * (time.perf_counter() - t0) - rays.timings["prepare"] - rays.timings["march"]
    if rays.samples is not None:
        cost["samples"], cost["bricks"] = int(rays.samples.sum()), int(rays.bricks.sum())
        cost["samples_per_ray"] = cost["samples"] / cost["rays"]
    write_pixels(lightfield, flat, rays.rgb)
    return rays.rgb
