"""Choose the ``k`` largest scores of a light field with a histogram threshold (a two-level radix select).

Re-casting needs the budget's highest reliability scores out of ``V·H·W`` of them (4·10⁶ at 256², 8×8), in
ascending index order. A partition (``np.argpartition``) moves every value; this instead maps each score to a
32-bit key whose unsigned order is the float order, counts the keys' upper 16 bits in one pass, finds the bin
where the ``k``-th largest lies, counts that bin's lower 16 bits in a second pass over the same data, and so
knows the ``k``-th largest key exactly. A last pass writes every index above it, and as many equal to it as
the budget still needs, lowest index first (ties, most often exact zeros, are taken in index order). Every
pass is one job per view, and the output comes out sorted because the views' shares are written at their
prefix-summed offsets.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["select_above", "select_largest"]

_BINS = 1 << 16


@numba.njit(cache=True, inline="always")
def _key(x, b):  # pragma: no cover - compiled
    """The float32 ``x`` (bits ``b``) as a uint32 whose unsigned order is the float order (-0.0 and 0.0 alike); NaN
    and -inf get 0, below every finite score."""
    if x != x or x == -np.inf:
        return np.uint32(0)
    if x == 0:  # -0.0 equals 0.0: one key, so that the two tie (in index order) as the floats do
        return np.uint32(0x80000000)
    if b & np.uint32(0x80000000):
        return ~b
    return b | np.uint32(0x80000000)


@numba.njit(parallel=True, cache=True, boundscheck=False)
def _histogram(score, skip, shift, mask_hi, want_hi, hist):  # pragma: no cover - compiled
    """Per-thread histograms ``hist [threads, 65536]`` (zeroed by the caller) of ``(key >> shift) & 0xFFFF`` over
    keys whose upper bits ``key >> 16`` equal ``want_hi`` (when ``mask_hi``)."""
    V, N = score.shape
    bits = score.view(np.uint32)
    for v in numba.prange(V):
        h = hist[numba.get_thread_id()]
        if skip[v]:
            continue
        for i in range(N):
            k = _key(score[v, i], bits[v, i])
            if mask_hi and (k >> np.uint32(16)) != want_hi:
                continue
            h[(k >> np.uint32(shift)) & np.uint32(0xFFFF)] += 1


@numba.njit(cache=True)
def _bin_of_rank(hist_total, rank):  # pragma: no cover - compiled
    """The bin (counting from the top) that holds the ``rank``-th largest value (1-based) and how many values lie
    in the bins above it."""
    above = 0
    for b in range(hist_total.shape[0] - 1, -1, -1):
        c = hist_total[b]
        if above + c >= rank:
            return b, above
        above += c
    return 0, above


@numba.njit(parallel=True, cache=True, boundscheck=False)
def _count(score, skip, thr, gt, eq):  # pragma: no cover - compiled
    V, N = score.shape
    bits = score.view(np.uint32)
    for v in numba.prange(V):
        a = 0
        e = 0
        if not skip[v]:
            for i in range(N):
                k = _key(score[v, i], bits[v, i])
                if k > thr:
                    a += 1
                elif k == thr:
                    e += 1
        gt[v] = a
        eq[v] = e


@numba.njit(parallel=True, cache=True, boundscheck=False)
def _collect(score, skip, thr, take_eq, offset, out):  # pragma: no cover - compiled
    """Write view ``v``'s indices with key > thr, and its first ``take_eq[v]`` equal to thr, from ``offset[v]``."""
    V, N = score.shape
    bits = score.view(np.uint32)
    for v in numba.prange(V):
        if skip[v]:
            continue
        j = offset[v]
        t = take_eq[v]
        base = v * N
        for i in range(N):
            k = _key(score[v, i], bits[v, i])
            if k > thr:
                out[j] = base + i
                j += 1
            elif k == thr and t > 0:
                out[j] = base + i
                j += 1
                t -= 1


def _prepare(score: np.ndarray, skip_views) -> tuple[np.ndarray, np.ndarray]:
    V = score.shape[0]
    s = np.ascontiguousarray(score.reshape(V, -1), dtype=np.float32)
    skip = np.zeros(V, np.bool_)
    skip[list(skip_views)] = True
    return s, skip


def _write(score, skip, thr: int, take_total: int | None) -> np.ndarray:
    V = score.shape[0]
    gt = np.empty(V, np.int64)
    eq = np.empty(V, np.int64)
    _count(score, skip, np.uint32(thr), gt, eq)
    if take_total is None:  # everything at or above the threshold
        take = eq
    else:  # the budget's rest from the threshold's ties, lowest index first
        need = take_total - int(gt.sum())
        before = np.concatenate([[0], np.cumsum(eq)[:-1]])
        take = np.clip(need - before, 0, eq)
    counts = gt + take
    offset = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    out = np.empty(int(counts.sum()), np.int64)
    _collect(score, skip, np.uint32(thr), take.astype(np.int64), offset, out)
    return out


def select_largest(score: np.ndarray, k: int, skip_views=()) -> np.ndarray:
    """Flat indices (int64, ascending) of the ``k`` largest finite scores of ``score [V, …]`` outside the views
    ``skip_views``; ties at the ``k``-th value are taken lowest index first. ``-inf`` and NaN count below every
    finite score (they are taken only when fewer than ``k`` others remain).

    >>> select_largest(np.array([[0.0, 3.0, 1.0], [2.0, 0.0, 0.0]], np.float32), 3).tolist()
    [0, 1, 3]
    >>> select_largest(np.array([[5.0, 3.0], [2.0, 9.0]], np.float32), 2, skip_views=[1]).tolist()
    [0, 1]
    """
    s, skip = _prepare(score, skip_views)
    n = int((~skip).sum()) * s.shape[1]
    k = min(int(k), n)
    if k <= 0:
        return np.empty(0, np.int64)
    hist = np.zeros((numba.get_num_threads(), _BINS), np.int64)
    _histogram(s, skip, 16, False, np.uint32(0), hist)
    hi, above = _bin_of_rank(hist.sum(axis=0), k)
    hist[:] = 0
    _histogram(s, skip, 0, True, np.uint32(hi), hist)
    lo, _ = _bin_of_rank(hist.sum(axis=0), k - above)
    return _write(s, skip, (hi << 16) | lo, k)


def select_above(score: np.ndarray, threshold: float, skip_views=()) -> np.ndarray:
    """Flat indices (int64, ascending) of every score ``≥ threshold`` outside ``skip_views``."""
    s, skip = _prepare(score, skip_views)
    t = np.float32(threshold)
    return _write(s, skip, int(_key(t, t.view(np.uint32))), None)
