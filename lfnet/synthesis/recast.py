"""Selective exact re-casting: ray-cast exactly the pixels the reliability score flags, keep the warp elsewhere.

The knob ``recast`` (``synthesise(..., recast=...)``, ``lfnet-synth recast=...``) trades speed for accuracy
continuously: ``0`` is the warp alone, a fraction ``f`` in (0, 1] re-casts the ``round(f · (V − 1) · H · W)``
non-reference pixels with the highest reliability score (:mod:`lfnet.synthesis.reliability`), so ``1.0`` ray-casts
every view, and ``"auto"`` re-casts every pixel whose score is ≥ 1 (a term at or over its threshold). The
*oracle* ranking (:func:`oracle_pixels`) uses the true error instead and bounds what any mask can reach.
"""

from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["RECAST_FORMS", "oracle_pixels", "parse_recast", "select_pixels", "write_pixels"]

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

    Args:
        score: ``[V, H, W]`` reliability score (higher = less reliable).
        recast: a parsed :func:`parse_recast` value.
        reference_view: never re-cast (it is the ray-cast reference); a list of views with several references.
    """
    V, H, W = score.shape
    s = score.reshape(-1).to("cpu", torch.float32).clone()
    refs = sorted({int(r) for r in np.atleast_1d(np.asarray(reference_view)).tolist()})
    for r in refs:
        s[r * H * W : (r + 1) * H * W] = -math.inf
    if recast == "auto":
        idx = torch.nonzero(s >= 1.0).reshape(-1)
    else:
        k = _budget(float(recast), (V - len(refs)) * H * W)
        if k == 0:
            return torch.empty(0, dtype=torch.int64)
        idx = torch.from_numpy(_top_k(s.numpy(), k))
    return torch.sort(idx).values


def _top_k(a: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` largest values of ``a`` (``-inf`` never, unless fewer than ``k`` others remain).

    Most scores are exactly 0 (flat areas cost nothing): numpy's introselect degrades on that many ties (measured:
    1.1 s for 4·10⁶ values, against 36–84 ms without them), so only the positive scores are partitioned, and
    zero scores fill the rest of the budget in index order."""
    pos = np.flatnonzero(a > 0)
    if pos.size >= k:
        return pos[np.argpartition(a[pos], pos.size - k)[pos.size - k :]]
    rest = np.flatnonzero(a == 0)[: k - pos.size]
    if pos.size + rest.size < k:  # negative scores (never from the analytic score), then what is left
        others = np.flatnonzero((a < 0) & np.isfinite(a))
        others = others[np.argsort(-a[others], kind="stable")][: k - pos.size - rest.size]
        rest = np.concatenate([rest, others])
    return np.concatenate([pos, rest])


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
