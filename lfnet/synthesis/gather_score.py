"""The reliability score from gathers only: what the backward warp reads, without a forward splat.

:mod:`lfnet.synthesis.reliability` finds disocclusions by splatting every reference pixel into every view (a
scatter and a second pass per view: 2–4× the warp's cost, measured). This computes the same four terms, in the
same units, from reads at the warp's own source position ``s = t + d(t)·Δ`` and at most :data:`N_PROBES` probes,
so the score costs about one more gather pass, about the warp's own cost (issue 20):

``footprint``, ``transparency``, ``outside``
    as there: the disparity range of the 2×2 taps at the read (one lookup in a per-reference table of 2×2
    ranges), ``|d_front − d|`` where the ray is semi-transparent (a per-reference table, read nearest), and the
    read's distance outside the image.
``disocclusion``, from two reads of the disparity:
    * *the read disagrees with the disparity that placed it*: ``|d(s) − d(t)|·|Δ|``. Where the read lands on a
      farther surface (``d(s) < d(t)``) the pixel is being filled with background the reference saw beside the
      edge: a disocclusion (measured by the gap, not given the splat's large ``hole_px``: that made the budgets'
      ranking worse on the heart and the 4× baseline, docs/benchmarks.md); where it lands on a nearer one, the
      edge is misplaced.
    * *a nearer surface lands here*: ``M`` is the largest disparity within reach of ``t`` (a max filter over
      ``R`` pixels, ``R`` the largest ``|Δ|`` times the disparity spread); the probe ``t + M·Δ`` tests whether
      that surface lands on ``t`` (its own disparity within ``land_px`` of ``M``, in pixels of misplacement);
      if not, the probe's disparity is the next guess (a fixed-point step, :data:`N_PROBES` at most), which walks
      down to the nearest surface that does. Then the warp reads the farther surface behind it:
      ``(M − d(t))·|Δ|``, weighted by the colour difference between that surface and the read, as the splat's
      occlusion conflict is.

The contrast weighting is the splat's. It approximates the splat's disocclusion term and is not calibrated as the
splat is (a hole the splat scores 16 may score 0.6 here), so it *ranks* the pixels of a re-cast budget
(``method="auto"``), and ``recast=auto``'s threshold (score ≥ 1) keeps the splat. The ranking is checked where it
matters: the share of the oracle's gain that re-casting by it reaches (``scripts/bench_recast.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.ndimage import maximum_filter1d

__all__ = ["gather_score"]

#: the farthest reach of the max filter, in pixels (a wider spread is clipped to it)
MAX_REACH_PX = 32
#: fixed-point probes for a nearer surface that lands on a pixel
N_PROBES = 3


@numba.njit(parallel=True, fastmath=True, cache=True, error_model="numpy", boundscheck=False)
def _gather_kernel(disp, foot, trans, weight, near, colour, has_colour, inv_cmin, shifts, inv_th, land_px,
                   n_probe, sat, score):  # fmt: skip  # pragma: no cover - compiled
    """disp, trans, weight, near (max-filtered disparity) [H, W]; foot [H, W] (2×2 ranges at each top-left tap);
    colour [C, H, W]; shifts [V, 2]; inv_th [4] → score [V, H, W]. One job per view and row, as the warp."""
    V = shifts.shape[0]
    H, W = disp.shape
    zero = np.float32(0.0)
    one = np.float32(1.0)
    half = np.float32(0.5)
    wmax = np.float32(W - 1)
    hmax = np.float32(H - 1)
    for job in numba.prange(V * H):
        v = job // H
        y = job - v * H
        dc, dr = shifts[v, 0], shifts[v, 1]
        mag = np.float32(math.sqrt(dc * dc + dr * dr))
        row = score[v, y]
        if mag == zero:
            row[:] = zero
            continue
        yf = np.float32(y)
        for x in range(W):
            dd = disp[y, x]
            sx = np.float32(x) + dd * dc
            sy = yf + dd * dr
            outside = max(zero, -sx, sx - wmax, -sy, sy - hmax)
            cx = min(max(sx, zero), wmax)
            cy = min(max(sy, zero), hmax)
            x0 = min(int(cx), W - 2)
            y0 = min(int(cy), H - 2)
            nx = int(cx + half)
            ny = int(cy + half)
            w = weight[ny, nx]
            rest = max(foot[y0, x0] * mag * inv_th[1], trans[ny, nx] * mag * inv_th[2], outside * inv_th[3])
            dis = abs(disp[ny, nx] - dd) * mag
            wd = w
            m = near[y, x]
            # a nearer surface within reach: does it land on this pixel? Fixed-point steps m ← d(t + m·Δ) from
            # the nearest disparity within reach walk down to the nearest surface that does
            landed = False
            qx = x
            qy = y
            for _ in range(n_probe):
                if (m - dd) * mag <= dis:
                    break
                qx = int(min(max(np.float32(x) + m * dc, zero), wmax) + half)
                qy = int(min(max(yf + m * dr, zero), hmax) + half)
                dq = disp[qy, qx]
                if abs(dq - m) * mag <= land_px:
                    landed = True
                    break
                m = dq
            if landed:
                dis = (m - dd) * mag
                if has_colour:  # its colour against the colour read instead
                    diff = zero
                    for ch in range(colour.shape[0]):
                        diff = max(diff, abs(colour[ch, qy, qx] - colour[ch, ny, nx]))
                    wd = min(one, diff * inv_cmin)
            a = dis * inv_th[0]
            if sat > zero:  # a misplaced edge is at most all wrong: x·S / (S + x), monotone, no ties
                a = a * sat / (sat + a)
                rest = rest * sat / (sat + rest)
            row[x] = max(a * wd, rest * w)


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


def gather_score(d, front, alpha, colour, weight, shifts, settings) -> np.ndarray:
    """``[V, H, W]`` float32: the score of :func:`lfnet.synthesis.reliability.reliability_score` from gathers.

    Args:
        d, front, alpha: ``[H, W]`` float32 numpy, the disparity, the front's disparity and the opacity.
        colour: ``[C, H, W]`` float32 numpy or ``None``; weight: ``[H, W]`` the contrast weight.
        shifts: ``[V, 2]`` float32 grid offsets ``(Δcol, Δrow)``; settings: :class:`ReliabilitySettings`.
    """
    H, W = d.shape
    s = settings
    mag = float(np.sqrt((shifts.astype(np.float64) ** 2).sum(axis=1)).max()) if len(shifts) else 0.0
    reach = int(min(MAX_REACH_PX, math.ceil(mag * float(d.max() - d.min())) + 1)) if d.size else 0
    near = maximum_filter1d(maximum_filter1d(d, 2 * reach + 1, axis=0), 2 * reach + 1, axis=1)
    semi = (alpha > s.alpha_low) & (alpha < s.alpha_high)
    trans = np.where(semi, np.abs(front - d), 0.0).astype(np.float32)
    col = np.zeros((3, 1, 1), np.float32) if colour is None else colour
    score = np.empty((len(shifts), H, W), np.float32)
    _gather_kernel(d, _tap_ranges(d), trans, weight, np.ascontiguousarray(near), col, colour is not None,
                   np.float32(1.0 / s.contrast_min), shifts, (1.0 / s.thresholds()).astype(np.float32),
                   np.float32(s.land_px), N_PROBES,
                   np.float32(s.saturate), score)  # fmt: skip
    return score
