"""Blend the warps of several reference views into one light field, per pixel, by their reliability.

Each target view has up to K candidates (its nearest references, :func:`lfnet.synthesis.references.nearest_references`),
each a warp of one reference to that view carrying what it read there: the colour, the disparity of the surface
it read, and the reliability score of that read (:func:`lfnet.synthesis.reliability.reliability_score` from that
reference: its largest misplacement term — disocclusion, footprint across a depth jump, transparency, outside —
over its threshold, weighted by the colour contrast; ≥ 1 unreliable). Per pixel:

1. **Reliable reads win.** A candidate whose score is ≥ 1 gives way to any candidate whose score is below 1.
2. **Depth conflicts resolve front-most.** Among the reliable candidates, one whose surface lies behind the
   front-most read by more than ``conflict_px`` pixels at its own distance (``(d_front − d)·|Δ|``) saw through a
   gap that the nearer reference closes: it is dropped.
3. **The rest are averaged**, weighted by ``1/|Δ|²`` (``|Δ|``: the view's distance from the reference in grid
   steps), so that a view next to a reference looks like that reference's warp.
4. Where no candidate is reliable, all are averaged with weights ``1/(|Δ|²·s⁴)``: the least unreliable dominates.

The blended score, which re-casting ranks, is the smallest of the pixel's candidates' scores: the blend is as
reliable as its best read, so the budget goes to pixels that no reference sees.
"""

from __future__ import annotations

import numba
import numpy as np
import torch

__all__ = ["CandidateTable", "blend_candidates"]


class CandidateTable:
    """Which slots of the candidate buffer belong to which target view.

    Args:
        pairs: per view, its candidates as ``(reference slot, distance)`` (an empty list for a reference view).
        views: the reference views' indices (slot order); cols: the grid's columns (for the view offsets).

    Attributes:
        order: the ``(view, reference slot, distance)`` of every buffer slot, grouped by reference slot.
        starts, counts: ``[V]`` int64: each view's first slot in ``order``'s per-view listing, and how many.
        slots: ``[M]`` int64: buffer slot of each per-view listing entry.
        distance: ``[M]`` float32: each per-view listing entry's distance.
        ref_slot: ``[M]`` int64, shifts: ``[M, 2]`` float32 ``(Δcol, Δrow)``: each buffer slot's reference and
            its target's offset from it.
    """

    def __init__(self, pairs: list[list[tuple[int, float]]], views: tuple[int, ...], cols: int) -> None:
        n_refs = 1 + max((r for p in pairs for r, _ in p), default=0)
        self.order = [(v, r, d) for r in range(n_refs) for v, p in enumerate(pairs) for rr, d in p if rr == r]
        slot_of = {(v, r): i for i, (v, r, _) in enumerate(self.order)}
        counts = [len(p) for p in pairs]
        self.counts = np.asarray(counts, np.int64)
        self.starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.slots = np.asarray([slot_of[(v, r)] for v, p in enumerate(pairs) for r, _ in p], np.int64)
        self.distance = np.asarray([d for p in pairs for _, d in p], np.float32)
        self.ref_slot = np.asarray([r for _, r, _ in self.order], np.int64)
        self.shifts = np.asarray([(v % cols - views[r] % cols, v // cols - views[r] // cols)
                                  for v, r, _ in self.order], np.float32).reshape(-1, 2)  # fmt: skip

    def __len__(self) -> int:
        return len(self.order)

    def targets(self, ref_slot: int) -> tuple[list[int], slice]:
        """The target views of reference ``ref_slot`` and their contiguous slice of the buffer."""
        idx = [i for i, (_, r, _) in enumerate(self.order) if r == ref_slot]
        if not idx:
            return [], slice(0, 0)
        return [self.order[i][0] for i in idx], slice(idx[0], idx[-1] + 1)


@numba.njit(parallel=True, fastmath=True, cache=True, error_model="numpy", boundscheck=False)
def _blend_kernel(cand, score, starts, counts, slots, dist, conflict_px, out, out_score):  # pragma: no cover
    """cand ``[M, 4, H, W]`` (r, g, b, disparity read), score ``[M, H, W]``; per view ``starts``/``counts`` into
    ``slots``/``dist`` → out ``[V, 3, H, W]``, out_score ``[V, H, W]`` (views with no candidate untouched)."""
    V = starts.shape[0]
    H, W = cand.shape[2], cand.shape[3]
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for v in numba.prange(V):
        n = counts[v]
        if n == 0:
            continue
        s0 = starts[v]
        for y in range(H):
            for x in range(W):
                front = np.float32(-np.inf)
                best = np.float32(np.inf)
                for j in range(n):
                    m = slots[s0 + j]
                    s = score[m, y, x]
                    best = min(best, s)
                    if s < one:
                        front = max(front, cand[m, 3, y, x])
                reliable = best < one
                cr = zero
                cg = zero
                cb = zero
                wsum = zero
                for j in range(n):
                    m = slots[s0 + j]
                    d = dist[s0 + j]
                    s = score[m, y, x]
                    if reliable:
                        if s >= one or (front - cand[m, 3, y, x]) * d > conflict_px:
                            continue
                        w = one / (d * d)
                    else:  # every s ≥ 1 here: the weight is finite
                        s2 = s * s
                        w = one / (d * d * s2 * s2)
                    cr += w * cand[m, 0, y, x]
                    cg += w * cand[m, 1, y, x]
                    cb += w * cand[m, 2, y, x]
                    wsum += w
                inv = one / wsum
                out[v, 0, y, x] = cr * inv
                out[v, 1, y, x] = cg * inv
                out[v, 2, y, x] = cb * inv
                out_score[v, y, x] = best


def blend_candidates(
    candidates: torch.Tensor,
    scores: torch.Tensor,
    table: CandidateTable,
    out: torch.Tensor,
    out_score: torch.Tensor,
    conflict_px: float = 1.0,
) -> None:
    """Blend every target view's candidates into ``out`` (module docstring), in place.

    Args:
        candidates: ``[M, 4, H, W]`` float32 CPU: each slot's warped colour and the disparity it read (the warp
            of ``[r, g, b, disparity]``).
        scores: ``[M, H, W]`` float32 CPU: each slot's reliability score.
        table: which slots belong to which view (:class:`CandidateTable`).
        out: ``[V, 3, H, W]`` float32 CPU: the blended views (views without candidates are left as they are).
        out_score: ``[V, H, W]`` float32 CPU: the blended score (the smallest of the pixel's candidates').
        conflict_px: how far behind the front-most reliable read (pixels at its distance) a read is dropped.
    """
    M = len(table)
    if candidates.shape[:2] != (M, 4) or scores.shape != (M, *candidates.shape[2:]):
        raise ValueError(f"candidates must be [{M}, 4, H, W] and scores [{M}, H, W]; got {tuple(candidates.shape)}, "
                         f"{tuple(scores.shape)}")  # fmt: skip
    _blend_kernel(candidates.contiguous().numpy(), scores.contiguous().numpy(), table.starts, table.counts,
                  table.slots, np.maximum(table.distance, np.float32(1e-6)), np.float32(conflict_px), out.numpy(),
                  out_score.numpy())  # fmt: skip
