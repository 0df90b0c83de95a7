"""How much of the warp's error a residual network removes, and why not more (``scripts/residual_diagnostics.py``).

For one light field, with ``warped`` the warp, ``out = clamp(warped + net(...), 0, 1)`` the network's output and
``target`` the ray-cast light field (the reference view excluded, as everywhere):

- ``needed = target − warped`` — the residual a perfect network would add;
- ``added = out − warped`` — the residual the network did add (after the clamp);
- ``needed_abs``, ``added_abs`` — their mean magnitudes, and ``amplitude = added_abs / needed_abs``;
- ``correlation`` — cosine similarity of ``added`` and ``needed`` over all pixels: is the direction right?
- ``mse_gain = 1 − MSE(out) / MSE(warped)`` — the share of the warp's squared error removed (negative: worse);
- ``best_scale = ⟨needed, added⟩ / ⟨added, added⟩`` and ``scaled_gain`` — the gain the same residual would give
  scaled by that one number (before the clamp), i.e. ``correlation²``: a residual with the right direction but collapsed
  amplitude shows a small ``amplitude``, a ``best_scale`` ≫ 1 and ``scaled_gain`` ≫ ``mse_gain``; a residual that
  is mostly noise has ``correlation`` ≈ 0 and no scale helps.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch

__all__ = ["RESIDUAL_KEYS", "residual_statistics", "summarise_residuals"]

RESIDUAL_KEYS = ("needed_abs", "added_abs", "amplitude", "correlation", "mse_gain", "best_scale", "scaled_gain")


def residual_statistics(out: torch.Tensor, warped: torch.Tensor, target: torch.Tensor, ref_view: int) -> dict:
    """The statistics of the module docstring for one light field ``[V, C, H, W]`` (floats in [0, 1]).

    >>> t = torch.rand(4, 3, 5, 5); w = t.clone(); w[1:] += 0.1
    >>> s = residual_statistics(t, w, t, ref_view=0)  # a perfect network
    >>> round(s["mse_gain"], 6), round(s["correlation"], 6), round(s["amplitude"], 6)
    (1.0, 1.0, 1.0)
    """
    if not (out.shape == warped.shape == target.shape) or out.ndim != 4:
        raise ValueError(f"out, warped and target must share one [V, C, H, W] shape; got {out.shape}, {warped.shape}")
    keep = [v for v in range(out.shape[0]) if v != ref_view]
    needed = (target[keep] - warped[keep]).double().flatten()
    added = (out[keep] - warped[keep]).double().flatten()
    nn_, aa, na = float(needed @ needed), float(added @ added), float(needed @ added)
    err_warp = nn_
    err_out = float(((target[keep] - out[keep]).double() ** 2).sum())
    scale = na / aa if aa > 0 else 0.0
    return {
        "needed_abs": float(needed.abs().mean()),
        "added_abs": float(added.abs().mean()),
        "amplitude": float(added.abs().mean() / needed.abs().mean()) if nn_ > 0 else float("nan"),
        "correlation": na / (nn_ * aa) ** 0.5 if nn_ > 0 and aa > 0 else 0.0,
        "mse_gain": 1.0 - err_out / err_warp if err_warp > 0 else 0.0,
        "best_scale": scale,
        # the error of warped + scale·added is ‖needed − scale·added‖² = nn − na²/aa
        "scaled_gain": (na * na / aa) / err_warp if err_warp > 0 and aa > 0 else 0.0,
    }


def summarise_residuals(rows: Sequence[Mapping]) -> dict:
    """Median of each statistic over light fields (medians: single light fields with tiny errors dominate means)."""
    return {k: float(np.nanmedian([r[k] for r in rows])) for k in RESIDUAL_KEYS} | {"n": len(rows)}
