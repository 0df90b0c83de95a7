"""The reliability score from gathers only: what the backward warp reads, without a forward splat.

:mod:`lfnet.synthesis.reliability` finds disocclusions by splatting every reference pixel into every view (a
scatter and a second pass per view: 2–4× the warp's cost, measured). This computes the same four terms, in the
same units, from reads at the warp's own source position ``s = t + d(t)·Δ`` and at most :data:`N_PROBES` probes,
and an epipolar search, so the score costs one gather pass and a search (1.4–3.1 steps a pixel, measured; issue 20):

``footprint``, ``transparency``, ``outside``
    as there: the disparity range of the 2×2 taps at the read (one lookup in a per-reference table of 2×2
    ranges), ``|d_front − d|`` where the ray is semi-transparent (a per-reference table, read nearest), and the
    read's distance outside the image.
``disocclusion``, from two reads of the disparity:
    * *the read disagrees with the disparity that placed it*: ``|d(s) − d(t)|·|Δ|``. Where the read lands on a
      nearer surface, the edge is misplaced. Where it lands on a farther one (``d(s) < d(t)``) and no surface
      lands on ``t`` (the landing search below crosses a depth edge), the pixel is being filled with background
      the reference saw beside the edge: a hole, measured by the gap (not given the splat's large ``hole_px``:
      that made the budgets' ranking worse on the heart and the 4× baseline, docs/benchmarks.md), weighted by how
      much the background varies over the gap beyond the read (a stretched black background is right). Where a
      surface does land, the relocation term scores the colour that changes, and the gap counts for nothing
      (without the relocation, every farther read is scored by its gap).
    * *a nearer surface lands here*: ``M`` is the largest disparity within reach of ``t`` (a max filter over
      ``R`` pixels, ``R`` the largest ``|Δ|`` times the disparity spread); the probe ``t + M·Δ`` tests whether
      that surface lands on ``t`` (its own disparity within ``land_px`` of ``M``, in pixels of misplacement);
      if not, the probe's disparity is the next guess (a fixed-point step, :data:`N_PROBES` at most), which walks
      down to the nearest surface that does. Then the warp reads the farther surface behind it:
      ``(M − d(t))·|Δ|``, weighted by the colour difference between that surface and the read, as the splat's
      occlusion conflict is.

``relocation`` (a fifth term, in colour; ``ReliabilitySettings.relocation``, 0: off)
    The warp takes the disparity at the target (the paper's read), but the surface that really lands on ``t`` is
    the nearest ``c`` with ``d(t + c·Δ) = c``. That is searched along the epipolar segment, from the largest
    disparity on it (a max filter read at the segment's middle) downwards in ``land_px`` steps of misplacement.
    The term is the squared colour change between what the warp shows and the landing surface's colour, over
    ``contrast_min²``: a change of ``contrast_min`` weighs as much as a term at its threshold. It is *added* to
    the largest term. It is what the other terms miss on the heart and the 4× baseline: there the mask spent
    the budget on reads that land on the black background beside a vessel, where the paper's read is right,
    and missed the misplaced vessel edges (``scripts/recast_diagnostics.py``, docs/benchmarks.md).

**View balance** (``ReliabilitySettings.view_balance``, a power ``γ``; 0: off). The quality is the mean of the
views' PSNR, and a pixel's error is worth more in a view with less error: each view's scores are divided by the
view's mean score to the power ``γ`` (plus :data:`BALANCE_FLOOR` of the views' mean). Only a ranking is balanced;
:func:`lfnet.synthesis.reliability.score_settings` turns it off for a thresholded score.

**Flat reads cost nothing.** A read whose one-colour neighbourhood reaches every colour its terms could read (a
landing or a probe at most ``(d_max − d_min)·|Δ|`` away, plus the taps) scores exactly 0 with one lookup in a
chessboard distance map (the black background: 64–81 % of the pixels of the scenes of ``bench_recast.py``).

The contrast weighting is the splat's. It approximates the splat's disocclusion term and is not calibrated as the
splat is (a hole the splat scores 16 may score 0.6 here), so it *ranks* the pixels of a re-cast budget
(``method="auto"``), and ``recast=auto``'s threshold (score ≥ 1) keeps the splat. The ranking is checked where it
matters: the share of the oracle's gain that re-casting by it reaches (``scripts/bench_recast.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from lfnet.synthesis.warp import bilinear_at

__all__ = ["gather_score"]

#: the farthest reach of the max filter, in pixels (a wider spread is clipped to it)
MAX_REACH_PX = 32
#: fixed-point probes for a nearer surface that lands on a pixel
N_PROBES = 3
#: the landing search's most steps per pixel (a wider segment is searched in coarser steps; the scenes of
#: bench_recast.py take at most 33 at land_px = 0.5)
MAX_SEARCH_STEPS = 64
#: the relocation is not read where the landing surface is within this many pixels of the read
SKIP_PX = 0.25
#: the view balance's floor: a view's mean score plus this share of all views' mean (no view divides by ~0)
BALANCE_FLOOR = 0.01


@numba.njit(fastmath=True, cache=True, error_model="numpy", boundscheck=False, inline="always")
def colour_gap(colour, ay, ax, by, bx):  # pragma: no cover - compiled
    """The largest channel difference of ``colour [C, H, W]`` between pixels ``(ay, ax)`` and ``(by, bx)``."""
    diff = np.float32(0.0)
    for ch in range(colour.shape[0]):
        diff = max(diff, abs(colour[ch, ay, ax] - colour[ch, by, bx]))
    return diff


@numba.njit(fastmath=True, cache=True, error_model="numpy", boundscheck=False, inline="always")
def _landing(disp, xf, yf, dc, dr, mag, c_top, c_low, step_px):  # pragma: no cover - compiled
    """The nearest disparity ``c`` in ``[c_low, c_top]`` whose surface lands on ``(xf, yf)``: ``d(t + c·Δ) = c``.

    Searched from ``c_top`` (no surface nearer than it can land here) downwards in steps of ``step_px`` pixels of
    misplacement (nearest reads), linear between the two steps that bracket the first crossing. Every disparity is
    ≥ ``c_low``, so the search ends at ``c_low`` at the latest; a depth edge with nothing landing in between (a
    disocclusion) is found as a crossing at the edge. Returns ``(c, jump)``: ``jump`` is how much more the
    disparity changes across the bracketing step than the step itself, in pixels of misplacement (about 0 where a
    surface lands, large at such an edge)."""
    H, W = disp.shape
    zero = np.float32(0.0)
    half = np.float32(0.5)
    wmax = np.float32(W - 1)
    hmax = np.float32(H - 1)
    c_prev = c_top
    py = int(min(max(yf + c_top * dr, zero), hmax) + half)
    f_prev = disp[py, int(min(max(xf + c_top * dc, zero), wmax) + half)] - c_top
    if f_prev >= zero:
        return c_top, zero
    # land_px steps, or coarser ones where the segment would take more than MAX_SEARCH_STEPS (extreme disparities)
    dcst = max(step_px / mag, (c_top - c_low) / np.float32(MAX_SEARCH_STEPS))
    n = min(int(math.ceil((c_top - c_low) / dcst)), MAX_SEARCH_STEPS)
    for i in range(1, n + 1):
        c = max(c_top - np.float32(i) * dcst, c_low)
        f = disp[int(min(max(yf + c * dr, zero), hmax) + half), int(min(max(xf + c * dc, zero), wmax) + half)] - c
        if f >= zero:  # the jump: how much more the disparity changes across the step than the step itself
            return c + (c_prev - c) * (f / (f - f_prev)), (f - f_prev - (c_prev - c)) * mag
        c_prev = c
        f_prev = f
    return c_low, zero


@numba.njit(parallel=True, fastmath=True, cache=True, error_model="numpy", boundscheck=False)
def _gather_kernel(disp, foot, trans, weight, flat, near, seg_near, c_mid, c_low, c_high, colour, has_colour, warped,
                   has_warped, inv_cmin, shifts, inv_th, step_px, n_probe, reloc, skip_px, sat, score,
                   row_sum):  # fmt: skip  # pragma: no cover - compiled
    """disp, trans, weight, near (max-filtered disparity, read at ``t + c_mid·Δ``) [H, W]; foot [H, W] (2×2 ranges
    at each top-left tap); colour [C, H, W]; shifts [V, 2]; inv_th [4] → score [V, H, W]. One job per view and
    row, as the warp."""
    V = shifts.shape[0]
    H, W = disp.shape
    zero = np.float32(0.0)
    one = np.float32(1.0)
    half = np.float32(0.5)
    wmax = np.float32(W - 1)
    hmax = np.float32(H - 1)
    relocating = has_colour and reloc > zero
    for job in numba.prange(V * H):
        v = job // H
        y = job - v * H
        dc, dr = shifts[v, 0], shifts[v, 1]
        mag = np.float32(math.sqrt(dc * dc + dr * dr))
        row = score[v, y]
        total = zero
        if mag == zero:
            row[:] = zero
            row_sum[v, y] = zero
            continue
        yf = np.float32(y)
        for x in range(W):
            xf = np.float32(x)
            dd = disp[y, x]
            sx = xf + dd * dc
            sy = yf + dd * dr
            outside = max(zero, -sx, sx - wmax, -sy, sy - hmax)
            cx = min(max(sx, zero), wmax)
            cy = min(max(sy, zero), hmax)
            x0 = min(int(cx), W - 2)
            y0 = min(int(cy), H - 2)
            nx = int(cx + half)
            ny = int(cy + half)
            # every colour this pixel's terms read (a landing or a probe at t + c·Δ, c in [c_low, c_high], and their
            # taps) lies within the read's one-colour reach: all of them weigh 0, the score is exactly 0
            if np.float32(flat[ny, nx]) >= max(c_high - dd, dd - c_low) * mag + np.float32(2.0):
                row[x] = zero
                continue
            w = weight[ny, nx]
            rest = max(foot[y0, x0] * mag * inv_th[1], trans[ny, nx] * mag * inv_th[2], outside * inv_th[3])
            gap = (disp[ny, nx] - dd) * mag
            c = dd
            hole = True
            if relocating:  # the surface that lands here, searched down from the nearest on the epipolar segment
                mx = int(min(max(xf + c_mid * dc, zero), wmax) + half)
                my = int(min(max(yf + c_mid * dr, zero), hmax) + half)
                c_top = seg_near[my, mx]
                if (c_top - dd) * mag <= skip_px and abs(gap) <= skip_px:
                    hole = False  # nothing nearer on the segment, and the read lands on its own disparity
                else:
                    c, jump = _landing(disp, xf, yf, dc, dr, mag, c_top, c_low, step_px)
                    hole = jump > step_px
            # a read on a farther surface is a hole where nothing lands; where a surface does, the relocation
            # scores the colour it changes, not the gap (beside a thin vessel on black the paper's read is right,
            # and the gap was the mask's waste)
            dis = abs(gap) if hole else max(gap, zero)
            wd = w
            if relocating and hole and gap < zero:
                # the hidden background is worth a ray where it varies: the read against the read moved on by the
                # gap, away from the near surface (+Δ)
                u = min(max(-gap, one), np.float32(8.0)) / mag
                px = int(min(max(cx + u * dc, zero), wmax) + half)
                py = int(min(max(cy + u * dr, zero), hmax) + half)
                wd = min(w, colour_gap(colour, py, px, ny, nx) * inv_cmin)
            m = near[y, x]
            # a nearer surface within reach: does it land on this pixel? Fixed-point steps m ← d(t + m·Δ) from
            # the nearest disparity within reach walk down to the nearest surface that does
            landed = False
            qx = x
            qy = y
            for _ in range(n_probe):
                if (m - dd) * mag <= dis:
                    break
                qx = int(min(max(xf + m * dc, zero), wmax) + half)
                qy = int(min(max(yf + m * dr, zero), hmax) + half)
                dq = disp[qy, qx]
                if abs(dq - m) * mag <= step_px:
                    landed = True
                    break
                m = dq
            if landed:
                dis = (m - dd) * mag
                if has_colour:  # its colour against the colour read instead
                    wd = min(one, colour_gap(colour, qy, qx, ny, nx) * inv_cmin)
            a = dis * inv_th[0]
            if sat > zero:  # a misplaced edge is at most all wrong: x·S / (S + x), monotone, no ties
                a = a * sat / (sat + a)
                rest = rest * sat / (sat + rest)
            out = max(a * wd, rest * w)
            if relocating and abs(c - dd) * mag > skip_px:  # the colour change if the read moved there
                lx = min(max(xf + c * dc, zero), wmax)
                ly = min(max(yf + c * dr, zero), hmax)
                moved = zero
                for ch in range(colour.shape[0]):
                    read = warped[v, ch, y, x] if has_warped else bilinear_at(colour[ch], cx, cy)
                    e = bilinear_at(colour[ch], lx, ly) - read
                    moved += e * e
                out += reloc * moved * inv_cmin * inv_cmin
            row[x] = out
            total += out
        row_sum[v, y] = total


def _tap_ranges(d: np.ndarray) -> np.ndarray:
    """``[H, W]``: the disparity range over the 2×2 block whose top-left tap is each pixel (last row/column: the
    block clamped inside the image, as the gather clamps it)."""
    a, b, c, e = d[:-1, :-1], d[:-1, 1:], d[1:, :-1], d[1:, 1:]
    r = np.maximum(np.maximum(a, b), np.maximum(c, e)) - np.minimum(np.minimum(a, b), np.minimum(c, e))
    out = np.zeros_like(d)
    out[:-1, :-1] = r
    out[-1, :-1] = r[-1]
    out[:, -1] = out[:, -2]
    return out


def _max_filter(d: np.ndarray, reach: int) -> np.ndarray:
    """The largest disparity within ``reach`` pixels (a square window), as a contiguous array."""
    from scipy.ndimage import maximum_filter1d  # (imported here: 0.5 s that a run without re-casting never needs)

    k = 2 * reach + 1
    return np.ascontiguousarray(maximum_filter1d(maximum_filter1d(d, k, axis=0), k, axis=1))


def _flat_reach(weight: np.ndarray, has_colour: bool) -> np.ndarray:
    """``[H, W]`` int32: how far around each pixel the colour is one colour (0 where it is not, and everywhere
    without a colour image). Within the chessboard distance ``k`` to the nearest pixel of non-zero 3×3 contrast,
    every 3×3 block is of one colour, and they chain into one colour over the ``(2·k + 1)²`` window; where no
    pixel has contrast, ``H + W``."""
    if not has_colour:
        return np.zeros(weight.shape, np.int32)
    flat = weight == 0
    if flat.all():
        return np.full(weight.shape, sum(weight.shape), np.int32)
    from scipy.ndimage import distance_transform_cdt

    return distance_transform_cdt(flat, metric="chessboard").astype(np.int32)


def gather_score(d, front, alpha, colour, weight, shifts, settings, warped=None) -> np.ndarray:
    """``[V, H, W]`` float32: the score of :func:`lfnet.synthesis.reliability.reliability_score` from gathers.

    Args:
        d, front, alpha: ``[H, W]`` float32 numpy, the disparity, the front's disparity and the opacity.
        colour: ``[C, H, W]`` float32 numpy or ``None``; weight: ``[H, W]`` the contrast weight.
        shifts: ``[V, 2]`` float32 grid offsets ``(Δcol, Δrow)``; settings: :class:`ReliabilitySettings`.
    """
    H, W = d.shape
    s = settings
    lo, hi = (float(d.min()), float(d.max())) if d.size else (0.0, 0.0)
    mag = float(np.sqrt((shifts.astype(np.float64) ** 2).sum(axis=1)).max()) if len(shifts) else 0.0
    reach = int(min(MAX_REACH_PX, math.ceil(mag * (hi - lo)) + 1))
    near = _max_filter(d, reach)
    # the relocation's search: the epipolar segment t + c·Δ, c in [lo, hi], lies within 0.5·(hi − lo)·|Δ| of
    # t + c_mid·Δ (+1 for the taps); wider than the filter reaches: search from the nearest disparity in the image
    seg_reach = int(math.ceil(0.5 * (hi - lo) * mag)) + 1
    if colour is None or s.relocation == 0:
        seg_near = near  # (not read)
    else:
        seg_near = _max_filter(d, seg_reach) if seg_reach <= MAX_REACH_PX else np.full_like(d, hi)
    semi = (alpha > s.alpha_low) & (alpha < s.alpha_high)
    trans = np.where(semi, np.abs(front - d), 0.0).astype(np.float32)
    col = np.zeros((3, 1, 1), np.float32) if colour is None else colour
    flat = _flat_reach(weight, colour is not None)
    lf = np.zeros((1, 1, 1, 1), np.float32) if warped is None else warped
    if warped is not None and warped.shape != (len(shifts), col.shape[0], H, W):
        raise ValueError(f"warped must be [V, C, H, W] = {(len(shifts), col.shape[0], H, W)}; got {warped.shape}")
    score = np.empty((len(shifts), H, W), np.float32)
    row_sum = np.empty((len(shifts), H), np.float32)
    _gather_kernel(d, _tap_ranges(d), trans, weight, flat, near, seg_near, np.float32(0.5 * (lo + hi)), np.float32(lo),
                   np.float32(hi), col, colour is not None, lf, warped is not None, np.float32(1.0 / s.contrast_min),
                   shifts, (1.0 / s.thresholds()).astype(np.float32), np.float32(s.land_px), N_PROBES,
                   np.float32(s.relocation), np.float32(SKIP_PX), np.float32(s.saturate), score, row_sum)  # fmt: skip
    if s.view_balance > 0 and len(shifts):
        # the mean of views' PSNR gains most where a view's error is small: each view's scores over its mean score
        mean = row_sum.sum(axis=1, dtype=np.float64) / max(1, H * W)
        mean += BALANCE_FLOOR * mean.mean()
        factor = np.ones(len(mean), np.float64)
        factor[mean > 0] = mean[mean > 0] ** -s.view_balance  # an all-zero view (the reference) stays as it is
        score *= np.minimum(factor, 1e30).astype(np.float32)[:, None, None]  # (denormal means: no inf, no 0·inf)
    return score
