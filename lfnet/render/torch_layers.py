"""The torch marcher's depth layers: the numba kernel's segment rules (:mod:`lfnet.render.layers`) for ``m`` rays
at once.

The rules are sequential along a ray (a sample closes the open segment or joins it), so :meth:`LayerTracker.update`
walks a block's samples one by one, each step vectorised over the rays; the segment table has the same layout as
the kernel's (``[m, K + 1, 8]``: r, g, b, α, visible weight, Σ local weight·1/z, near, far) and goes through
the same :meth:`lfnet.render.layers.Layers.from_segments`. It is the reference the kernel is tested against and
the CUDA path, not the fast CPU path.
"""

from __future__ import annotations

import torch

__all__ = ["LayerTracker"]

_R, _G, _B, _A, _GW, _S, _ZN, _ZF = range(8)


def _mean_invz(tab: torch.Tensor) -> torch.Tensor:
    """``[..., 8]`` segments → their opacity-weighted mean 1/z (the mid-range 1/z where the opacity is 0)."""
    a = tab[..., _A]
    mid = 0.5 / tab[..., _ZN] + 0.5 / tab[..., _ZF]
    return torch.where(a > 0, tab[..., _S] / a.clamp_min(torch.finfo(a.dtype).tiny), mid)


def _merge_pair(front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
    """Front-over-back union of two segments ``[r, 8]`` (exact compositing)."""
    ta = (1.0 - front[:, _A])[:, None]
    out = front.clone()
    for f in (_R, _G, _B, _S):
        out[:, f] = front[:, f] + ta[:, 0] * back[:, f]
    out[:, _A] = 1.0 - ta[:, 0] * (1.0 - back[:, _A])
    out[:, _GW] = front[:, _GW] + back[:, _GW]
    out[:, _ZF] = back[:, _ZF]
    return out


def _merge_at(tab: torch.Tensor, i: torch.Tensor) -> torch.Tensor:
    """Merge slot ``i + 1`` into slot ``i`` of each row of ``tab [r, S, 8]`` and shift the rest forward."""
    r, S, _ = tab.shape
    ar = torch.arange(r, device=tab.device)
    merged = _merge_pair(tab[ar, i], tab[ar, i + 1])
    j = torch.arange(S, device=tab.device)[None, :]
    src = (j + (j > i[:, None]).long()).clamp(max=S - 1)
    out = tab.gather(1, src[..., None].expand(r, S, 8)).clone()
    out[ar, i] = merged
    out[:, -1] = 0.0  # the slot freed by the merge
    return out


class LayerTracker:
    """The open segment and the closed ones of ``m`` rays (same rules and order as the numba kernel)."""

    def __init__(self, m: int, K: int, inv_tol: float, stop: float, min_alpha: float, dtype, device) -> None:
        self.K, self.inv_tol, self.stop, self.min_alpha = K, inv_tol, stop, min_alpha
        self.table = torch.zeros(m, K + 1, 8, dtype=dtype, device=device)
        self.n = torch.zeros(m, dtype=torch.long, device=device)
        self.open = torch.zeros(m, 8, dtype=dtype, device=device)
        self.is_open = torch.zeros(m, dtype=torch.bool, device=device)
        self.acc_all = torch.zeros(m, dtype=dtype, device=device)

    @property
    def done(self) -> torch.Tensor:
        """``[m]`` bool: the ray's layers reached the stop opacity."""
        return self.acc_all >= self.stop

    def update(self, alpha: torch.Tensor, colour: torch.Tensor, z: torch.Tensor) -> None:
        """Add a block's samples ``alpha [m, S]`` (0 for invalid ones), ``colour [m, S, 3]`` (not premultiplied:
        :func:`~lfnet.render.torch_parts.query_volume` gives a slab's mean colour), eye depths ``z [m, S]``, in
        order, stopping each ray at the stop opacity."""
        for s in range(alpha.shape[1]):
            a = torch.where(self.done, torch.zeros_like(alpha[:, s]), alpha[:, s])
            c = a > 0
            if not c.any():
                continue
            invz = 1.0 / z[:, s]
            far = self.is_open & ((1.0 / self.open[:, _ZN] - invz).abs() > self.inv_tol)
            close = c & far
            if close.any():
                self._close(close)
            new = c & ~self.is_open
            if new.any():
                self.open[new] = 0.0
                self.open[new, _ZN] = z[new, s]
                self.is_open |= new
            o = self.open
            lcw = (1.0 - o[:, _A]) * a
            vis = (1.0 - self.acc_all) * a
            self.acc_all = self.acc_all + vis
            upd = torch.stack(
                [lcw * colour[:, s, 0], lcw * colour[:, s, 1], lcw * colour[:, s, 2], lcw, vis, lcw * invz],
                dim=1,
            )
            o[:, :6] = torch.where(c[:, None], o[:, :6] + upd, o[:, :6])
            o[:, _ZF] = torch.where(c, z[:, s], o[:, _ZF])

    def _close(self, rows_mask: torch.Tensor) -> None:
        rows = torch.nonzero(rows_mask).flatten()
        self.table[rows, self.n[rows]] = self.open[rows]
        self.n[rows] += 1
        self.is_open[rows] = False
        full = rows[self.n[rows] == self.K + 1]
        if full.numel():
            tab = self.table[full]
            w = tab[:, :, _GW]
            gap = _mean_invz(tab[:, :-1]) - _mean_invz(tab[:, 1:])
            cost = w[:, :-1] * w[:, 1:] / (w[:, :-1] + w[:, 1:]).clamp_min(1e-30) * gap * gap
            self.table[full] = _merge_at(tab, cost.argmin(dim=1))
            self.n[full] -= 1

    def result(self, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Close the open segments of ``rows`` and fold their faint ones: ``(table [r, K + 1, 8], count [r])``."""
        sel = torch.zeros_like(self.is_open)
        sel[rows] = True
        self._close(sel & self.is_open)
        tab, n = self.table[rows].clone(), self.n[rows].clone()
        S = tab.shape[1]
        slot = torch.arange(S, device=tab.device)[None, :]
        for _ in range(S):  # fold the first faint layer of every ray until none is left (the kernel's order)
            faint = (tab[:, :, _A] < self.min_alpha) & (slot < n[:, None]) & (n[:, None] > 1)
            has = faint.any(dim=1)
            if not has.any():
                break
            r = torch.nonzero(has).flatten()
            i = faint[r].to(torch.uint8).argmax(dim=1)
            t, nr = tab[r], n[r]
            m = _mean_invz(t)
            ar = torch.arange(r.numel(), device=tab.device)
            mi = m[ar, i]
            d_front = (m[ar, (i - 1).clamp(min=0)] - mi).abs()
            d_back = (m[ar, (i + 1).clamp(max=S - 1)] - mi).abs()
            front = torch.where(i == 0, False, torch.where(i == nr - 1, True, d_front <= d_back))
            tab[r] = _merge_at(t, torch.where(front, i - 1, i))
            n[r] = nr - 1
        return tab, n

    def select(self, keep: torch.Tensor) -> None:
        for name in ("table", "n", "open", "is_open", "acc_all"):
            setattr(self, name, getattr(self, name)[keep])
