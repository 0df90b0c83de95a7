"""The torch marcher's depth heuristics: :class:`HeuristicTracker` follows every heuristic of the live rays block by
block, from what :func:`~lfnet.render.torch_parts.composite_block` gives (definitions: :data:`lfnet.render.HEURISTICS`).
"""

from __future__ import annotations

import math

import torch

from .settings import RenderSettings
from .torch_parts import Composited, RaySamples

__all__ = ["HeuristicTracker"]


def _first_true(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per row: whether any entry is true and the index of the first true one."""
    any_ = mask.any(dim=1)
    idx = mask.to(torch.uint8).argmax(dim=1)  # first maximal value
    return any_, idx


class HeuristicTracker:
    """The depth heuristics of ``m`` rays, updated block by block (definitions: :data:`HEURISTICS`).

    Point samples report their own depth. A slab ``[t − Δs/2, t + Δs/2]`` locates an opacity crossing
    (``first_hit`` on its own opacity, ``threshold`` and ``two_layer`` on the accumulated one) inside itself
    by linear interpolation of the accumulated opacity, and stands at its midpoint ``t`` (its sample) for
    ``peak``, ``gradient`` and ``expected``.
    """

    _SLOTS = ("first_hit", "threshold", "low", "high", "peak", "gradient")

    def __init__(self, m: int, dtype: torch.dtype, device: torch.device, settings: RenderSettings, fh_alpha: float):
        self.depth = torch.full((6, m), math.inf, dtype=dtype, device=device)  # in _SLOTS order
        self.a_peak = torch.zeros(m, dtype=dtype, device=device)
        self.w_max = torch.zeros(m, dtype=dtype, device=device)
        self.sw = torch.zeros(m, dtype=dtype, device=device)
        self.swz = torch.zeros(m, dtype=dtype, device=device)
        self.levels = (settings.threshold, *settings.two_layer)
        self.fh_alpha = fh_alpha

    def update(self, samples: RaySamples, comp: Composited, alpha: torch.Tensor) -> None:
        z = samples.z
        zpt = samples.z_per_t[:, None]
        a = torch.where(comp.keep, alpha, torch.zeros_like(alpha))
        w = comp.weight
        crossed = comp.keep & (a > 0)
        if samples.slabs:  # a slab's midpoint is its sample; its front is half a step before
            frac = (self.fh_alpha / a.clamp_min(torch.finfo(a.dtype).tiny)).clamp(max=1.0)
            z_first = self._inside(samples.t + (frac - 0.5) * samples.step, samples) * zpt
        else:
            z_first = z
        for slot, cond, level in (
            (0, a > self.fh_alpha, None),
            (1, comp.acc_after >= self.levels[0], self.levels[0]),
            (2, comp.acc_after >= self.levels[1], self.levels[1]),
            (3, comp.acc_after >= self.levels[2], self.levels[2]),
        ):
            anyc, first = _first_true(crossed & cond)
            upd = anyc & torch.isinf(self.depth[slot])
            if not upd.any():
                continue
            if level is None:
                zc = z_first
            elif samples.slabs:
                frac = ((level - comp.acc_before) / w.clamp_min(torch.finfo(w.dtype).tiny)).clamp(0.0, 1.0)
                zc = self._inside(samples.t + (frac - 0.5) * samples.step, samples) * zpt
            else:
                zc = z
            self.depth[slot] = torch.where(upd, zc.gather(1, first[:, None])[:, 0], self.depth[slot])
        bmax, barg = a.max(dim=1)
        upd = bmax > self.a_peak
        self.depth[4] = torch.where(upd, z.gather(1, barg[:, None])[:, 0], self.depth[4])
        self.a_peak = torch.where(upd, bmax, self.a_peak)
        wmax_b, warg = w.max(dim=1)
        upd = wmax_b > self.w_max
        self.depth[5] = torch.where(upd, z.gather(1, warg[:, None])[:, 0], self.depth[5])
        self.w_max = torch.where(upd, wmax_b, self.w_max)
        self.sw = self.sw + w.sum(1)
        self.swz = self.swz + (w * z).sum(1)

    @staticmethod
    def _inside(t: torch.Tensor, samples: RaySamples) -> torch.Tensor:
        return torch.minimum(torch.maximum(t, samples.t_lo[:, None]), samples.t_hi[:, None])

    def result(self, rows: torch.Tensor) -> torch.Tensor:
        """``[6, len(rows)]`` eye depths in :data:`HEURISTICS` order for the rays ``rows`` (+inf: unmet)."""
        d = self.depth[:, rows]
        sw = self.sw[rows]
        two = torch.where(torch.isinf(d[3]), d[2], d[3])
        expected = torch.where(sw > 0, self.swz[rows] / sw.clamp_min(torch.finfo(sw.dtype).tiny), math.inf)
        return torch.stack([d[0], d[1], two, d[4], d[5], expected])

    def select(self, keep: torch.Tensor) -> None:
        self.depth = self.depth[:, keep]
        self.a_peak, self.w_max, self.sw, self.swz = (x[keep] for x in (self.a_peak, self.w_max, self.sw, self.swz))
