"""Where the check draws (:mod:`lfnet.synthesis.check`): the proposal over every non-reference view's warped pixels.

Per view, a share :data:`UNIFORM_SHARE` of the draws is uniform over the view's warped pixels (so that no weight can
blow up); the others pick a block of ``F × F`` pixels (``F`` such that a view has about :data:`PROPOSAL_SIDE` blocks
on its short side) ∝ the block's summed residual (every :data:`BLOCK_STRIDE`-th pixel, from the references' maps
alone: no pass over the light field), then a pixel in it ∝ its weight. A pixel's weight (``_weight``) is the
warp's residual there (``_residual``: the colour misplaced by a disocclusion, a nearer surface that lands on the
pixel, a read clamped at the border, the resampling error at the read), :data:`EDGE_WEIGHT` times the synthesised
view's own squared colour step, and a floor. The probability of a drawn pixel is the mixture's, exactly (what the
Horvitz–Thompson weights need). Re-cast pixels and the reference views are never drawn.

Everything here is what the synthesis already has (the references' colour and disparity, the synthesised views),
read in compiled passes; nothing is ray-cast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
import torch

__all__ = ["UNIFORM_SHARE", "Proposal", "build_proposal", "draw", "proposal_factor"]

#: the share of draws uniform over a view's warped pixels (so that no weight exceeds 1 / share times the error)
UNIFORM_SHARE = 0.5
#: the weight's floor beside the residual (squared colour): the resampling error every warped pixel has
FINE_FLOOR = 2e-5
#: the weight of the synthesised view's own squared colour step beside the residual
EDGE_WEIGHT = 0.3
#: the resampling term's weight on the squared second difference of the colour at the read (a bilinear read errs
#: by at most a quarter of it: 1/16 in squares)
INTERP_WEIGHT = 0.25
#: the nearer-surface levels the residual tries between a reference's smallest and largest disparity
LEVELS = 4
#: the block masses sum the residual over every this-many-th pixel in each direction
BLOCK_STRIDE = 3
#: the proposal's blocks: about this many on a view's short side
PROPOSAL_SIDE = 32


@dataclass
class Proposal:
    """Where the check draws: per view, a probability per block over the pixels still warped.

    Attributes:
        factor: the block side ``F`` in pixels; blocks: ``(hb, wb)``.
        prob: ``[V, hb·wb]`` float64, each free view's row summing to 1 (0 rows for exact views).
        free: ``[V, hb·wb]`` int64, the warped (not re-cast) pixels of each block.
        raw: ``[V]`` the mean residual per view (the rescaled per-view PSNR's level without a prediction).
        name: what it mixes (``timings.json["check"]["proposal"]``).
        colour, disp, ref_of, shifts: the references' maps, each view's reference and offset (the residual's input).
    """

    factor: int
    blocks: tuple[int, int]
    prob: np.ndarray
    free: np.ndarray
    raw: np.ndarray
    name: str
    colour: np.ndarray = field(repr=False, default=None)
    disp: np.ndarray = field(repr=False, default=None)
    ref_of: np.ndarray = field(repr=False, default=None)
    shifts: np.ndarray = field(repr=False, default=None)
    lo: np.ndarray = field(repr=False, default=None)
    hi: np.ndarray = field(repr=False, default=None)
    lf: np.ndarray = field(repr=False, default=None)


def proposal_factor(height: int, width: int) -> int:
    return max(1, int(round(min(height, width) / PROPOSAL_SIDE)))


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _read(img, c, x, y):  # pragma: no cover - compiled
    """Bilinear read of channel ``c`` of ``img [C, H, W]`` at ``(x, y)``, clamped to the image."""
    H, W = img.shape[1], img.shape[2]
    x = min(max(x, 0.0), W - 1.0)
    y = min(max(y, 0.0), H - 1.0)
    x0, y0 = min(int(x), max(W - 2, 0)), min(int(y), max(H - 2, 0))
    x1, y1 = min(x0 + 1, W - 1), min(y0 + 1, H - 1)
    fx, fy = x - x0, y - y0
    top = img[c, y0, x0] * (1.0 - fx) + img[c, y0, x1] * fx
    bot = img[c, y1, x0] * (1.0 - fx) + img[c, y1, x1] * fx
    return top * (1.0 - fy) + bot * fy


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _colour_step(colour, k, xa, ya, xb, yb):  # pragma: no cover - compiled
    C = colour.shape[1]
    e = 0.0
    for c in range(C):
        a = _read(colour[k], c, xa, ya) - _read(colour[k], c, xb, yb)
        e += a * a
    return e / C


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _residual(colour, disp, lo, hi, k, dc, dr, x, y):  # pragma: no cover - compiled
    """How wrong the backward warp's read at target pixel ``(x, y)`` of a view at offset ``(dc, dr)`` from
    reference ``k`` may be: the largest squared colour step (mean over channels) between its read
    ``s0 = t + d(t)·Δ`` and the read of another surface that belongs at ``t``: one refinement step's
    ``t + d(s0)·Δ`` (the read crossed a depth discontinuity: a disocclusion, or it left the image), or a nearer
    surface ``t + δ·Δ`` for :data:`LEVELS` disparities ``δ`` above ``d(t)`` in the reference's range
    ``[lo, hi]`` whose own disparity there is ``δ`` (it lands on ``t`` and hides what the warp read); a read
    clamped to the border by ``o`` pixels also counts the colour steps over ``o`` around where it was clamped, and
    every read its resampling error (:data:`INTERP_WEIGHT` times the colour's squared second difference there)."""
    d0 = disp[k, 0, y, x]
    x0, y0 = x + d0 * dc, y + d0 * dr
    d1 = _read(disp[k], 0, x0, y0)
    e = _colour_step(colour, k, x0, y0, x + d1 * dc, y + d1 * dr)
    C = colour.shape[1]
    H, W = disp.shape[2], disp.shape[3]
    xi, yi = min(max(int(x0 + 0.5), 1), W - 2), min(max(int(y0 + 0.5), 1), H - 2)
    curv = 0.0  # resampling: a bilinear read errs by up to a quarter of the colour's second difference
    for c in range(C):
        m = 2.0 * colour[k, c, yi, xi]
        cx = colour[k, c, yi, xi - 1] - m + colour[k, c, yi, xi + 1]
        cy = colour[k, c, yi - 1, xi] - m + colour[k, c, yi + 1, xi]
        curv += cx * cx + cy * cy
    e = max(e, INTERP_WEIGHT * curv / C)
    out = max(-x0, x0 - (W - 1), -y0, y0 - (H - 1))
    if out > 0.5:  # clamped to the border: what lies beyond varies as the border does over that distance
        xc, yc = min(max(x0, 0.0), W - 1.0), min(max(y0, 0.0), H - 1.0)
        e = max(
            e,
            _colour_step(colour, k, xc, yc, xc + out, yc),
            _colour_step(colour, k, xc, yc, xc - out, yc),
            _colour_step(colour, k, xc, yc, xc, yc + out),
            _colour_step(colour, k, xc, yc, xc, yc - out),
        )
    mag = math.sqrt(dc * dc + dr * dr)
    step = (hi[k] - lo[k]) / LEVELS
    tol = 0.5 * step + 0.5 / max(mag, 1e-6)
    for j in range(1, LEVELS + 1):
        dj = lo[k] + step * j
        if dj <= d0 + tol:
            continue
        xj, yj = x + dj * dc, y + dj * dr
        if abs(_read(disp[k], 0, xj, yj) - dj) <= tol:
            e = max(e, _colour_step(colour, k, x0, y0, xj, yj))
    return e


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _edge(lf, v, x, y):  # pragma: no cover - compiled
    """The synthesised view's squared colour step at ``(x, y)``: the largest to a 4-neighbour, mean over channels
    (what the warp gets wrong sits on edges: misplaced by a fraction of a pixel, or shaded for another view)."""
    C, H, W = lf.shape[1], lf.shape[2], lf.shape[3]
    xa, xb, ya, yb = max(x - 1, 0), min(x + 1, W - 1), max(y - 1, 0), min(y + 1, H - 1)
    g = 0.0
    for c in range(C):
        a = lf[v, c, y, x]
        g += max(
            (a - lf[v, c, y, xa]) ** 2,
            (a - lf[v, c, y, xb]) ** 2,
            (a - lf[v, c, ya, x]) ** 2,
            (a - lf[v, c, yb, x]) ** 2,
        )
    return g / C


@numba.njit(fastmath=True, cache=True, inline="always", boundscheck=False)
def _weight(lf, colour, disp, lo, hi, v, k, dc, dr, x, y):  # pragma: no cover - compiled
    return _residual(colour, disp, lo, hi, k, dc, dr, x, y) + EDGE_WEIGHT * _edge(lf, v, x, y) + FINE_FLOOR


@numba.njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
def _block_mass(colour, disp, lo, hi, ref_of, shifts, mask, factor, stride, out):  # pragma: no cover - compiled
    """``out [V, hb, wb]``: per block, the residual (plus the floor) summed over every ``stride``-th warped pixel
    in each direction; views with ``ref_of < 0`` are left at 0."""
    V, hb, wb = out.shape
    H, W = disp.shape[2], disp.shape[3]
    for j in numba.prange(V * hb):
        v, by = j // hb, j % hb
        k = ref_of[v]
        if k < 0:
            continue
        dc, dr = shifts[v, 0], shifts[v, 1]
        for bx in range(wb):
            m = 0.0
            for y in range(by * factor + (stride - 1) // 2, min((by + 1) * factor, H), stride):
                for x in range(bx * factor + (stride - 1) // 2, min((bx + 1) * factor, W), stride):
                    if mask.shape[0] and mask[v, y * W + x]:
                        continue
                    m += _residual(colour, disp, lo, hi, k, dc, dr, x, y) + FINE_FLOOR
            out[v, by, bx] = m


def _reference_maps(res, camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(colour [R, 3, H, W], disparity [R, 1, H, W], ref_of [V], shifts [V, 2])``: the references' colour and
    disparity, each view's nearest reference (−1 for the references) and its offset from it."""
    from lfnet.lightfield import view_offsets
    from lfnet.synthesis.disparity import zbuffer_to_disparity
    from lfnet.synthesis.references import nearest_references

    rows, cols = camera.grid
    V = rows * cols
    views = list(res.reference_views) or [camera.reference_view]
    if len(views) == 1:
        colour, disp = res.reference[None], res.disparity[None]
        near = [0] * V
    else:
        ref = res.reference_render
        colour = ref.rgb
        disp = torch.stack([zbuffer_to_disparity(ref.depth[res.settings.heuristic][k], camera).to(torch.float32)
                            for k in range(len(views))])  # fmt: skip
        near = [p[0][0] for p in nearest_references(camera.grid, tuple(views))]
    shifts = np.zeros((V, 2), np.float32)
    ref_of = np.asarray(near, np.int64)
    for k, view in enumerate(views):
        off = view_offsets(camera.grid, (view // cols, view % cols)).numpy()
        shifts[ref_of == k] = off[ref_of == k]
    ref_of[views] = -1
    as_np = lambda t: np.ascontiguousarray(t.detach().to("cpu", torch.float32).numpy())  # noqa: E731
    return as_np(colour), as_np(disp), ref_of, shifts


def _block_ids(height: int, width: int, factor: int) -> np.ndarray:
    """``[H·W]`` the block of every pixel (row-major blocks of ``F × F``)."""
    wb = -(-width // factor)
    y, x = np.divmod(np.arange(height * width), width)
    return (y // factor) * wb + x // factor


def build_proposal(res, camera, recast_mask: np.ndarray | None, exact_views) -> Proposal:
    """The check's proposal (module docstring) for the synthesis ``res``: ``recast_mask [V, H·W]`` bool (or
    ``None``) the re-cast pixels, ``exact_views`` the views never drawn."""
    V, H, W = camera.n_views, camera.height, camera.width
    f = proposal_factor(H, W)
    hb, wb = -(-H // f), -(-W // f)
    nb = hb * wb
    size = np.bincount(_block_ids(H, W, f), minlength=nb).astype(np.int64)
    free = np.tile(size, (V, 1))
    if recast_mask is not None:
        v, p = np.nonzero(recast_mask)
        free -= np.bincount(v * nb + _block_ids(H, W, f)[p], minlength=V * nb).reshape(V, nb)
    exact = sorted({int(x) for x in exact_views})
    free[exact] = 0
    colour, disp, ref_of, shifts = _reference_maps(res, camera)
    ref_of[exact] = -1
    mass = np.zeros((V, hb, wb), np.float64)
    mask = recast_mask if recast_mask is not None else np.zeros((0, 0), bool)
    lo, hi = disp.reshape(len(disp), -1).min(axis=1), disp.reshape(len(disp), -1).max(axis=1)
    lf = np.ascontiguousarray(res.lightfield.detach().to("cpu", torch.float32).numpy())
    _block_mass(colour, disp, lo, hi, ref_of, shifts, mask, f, max(1, min(BLOCK_STRIDE, f)), mass)
    mass = mass.reshape(V, nb) * (free > 0)
    total = mass.sum(axis=1, keepdims=True)
    fallback = free / np.maximum(free.sum(axis=1, keepdims=True), 1)
    prob = np.where(total > 0, mass / np.maximum(total, 1e-300), fallback)
    name = (f"{UNIFORM_SHARE:g} uniform + {1 - UNIFORM_SHARE:g} by the warp's fixed-point residual "
            f"({f}×{f} blocks, then per pixel)")  # fmt: skip
    return Proposal(f, (hb, wb), prob, free, mass.sum(axis=1) / np.maximum(free.sum(axis=1), 1), name, colour,
                    disp, ref_of, shifts, lo, hi, lf)  # fmt: skip


@numba.njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
def _fine_pick(
    lf, colour, disp, lo, hi, ref_of, shifts, mask, view, by, bx, factor, u, pick, pix, frac, weight
):  # pragma: no cover - compiled
    """Within each draw's block: the fine weight ``residual + floor`` of every warped pixel; where ``pick``, choose
    the pixel ∝ its weight with ``u``, else keep ``pix``; ``frac``: the pixel's weight over the block's sum."""
    H, W = disp.shape[2], disp.shape[3]
    for i in numba.prange(view.size):
        v = view[i]
        k = ref_of[v]
        dc, dr = shifts[v, 0], shifts[v, 1]
        y0, x0 = by[i] * factor, bx[i] * factor
        y1, x1 = min(y0 + factor, H), min(x0 + factor, W)
        n = (y1 - y0) * (x1 - x0)
        w = np.empty(n)
        total = 0.0
        for j in range(n):
            y, x = y0 + j // (x1 - x0), x0 + j % (x1 - x0)
            if mask.shape[0] and mask[v, y * W + x]:
                w[j] = 0.0
            else:
                w[j] = _weight(lf, colour, disp, lo, hi, v, k, dc, dr, x, y)
            total += w[j]
        if pick[i]:
            target, run = u[i] * total, 0.0
            for j in range(n):
                run += w[j]
                if run >= target and w[j] > 0.0:
                    pix[i] = (y0 + j // (x1 - x0)) * W + x0 + j % (x1 - x0)
                    break
        j = (pix[i] // W - y0) * (x1 - x0) + pix[i] % W - x0
        frac[i] = w[j] / total
        weight[i] = w[j]


def _inverse_cdf(prob: np.ndarray, view: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One block per draw: row ``view[i]`` of ``prob`` (each row summing to 1) at its quantile ``u[i]``."""
    cdf = np.cumsum(prob, axis=1)
    cdf /= np.maximum(cdf[:, -1:], 1e-300)
    cdf += np.arange(prob.shape[0])[:, None]  # row v spans (v, v + 1]: one search for every draw
    nb = prob.shape[1]
    b = np.searchsorted(cdf.ravel(), view + u, side="right") - view * nb
    return np.clip(b, 0, nb - 1)


def draw(prop: Proposal, camera, counts: np.ndarray, recast_mask, rng):
    """``counts[v]`` pixels of each view from the proposal: ``(flat indices, within-view probability, the
    proposal's weight)``; a share
    :data:`UNIFORM_SHARE` of the draws uniform over the view's warped pixels, the rest by block ∝ the blocks'
    mass, then within the block ∝ the fine weight; the probability of each pixel is the mixture's."""
    H, W, f = camera.height, camera.width, prop.factor
    view = np.repeat(np.arange(counts.size), counts)
    if not view.size:
        return np.empty(0, np.int64), np.empty(0), np.empty(0)
    uni = rng.random(view.size) < UNIFORM_SHARE
    block = _inverse_cdf(prop.prob, view, rng.random(view.size))
    block[uni] = _inverse_cdf(prop.free.astype(np.float64), view[uni], rng.random(int(uni.sum())))
    pix = np.full(view.size, -1, np.int64)
    pix[uni] = _uniform_in_blocks(block[uni], view[uni], prop, camera, recast_mask, rng)
    by, bx = np.divmod(block, prop.blocks[1])
    frac, weight = np.zeros(view.size), np.zeros(view.size)
    mask = recast_mask if recast_mask is not None else np.zeros((0, 0), bool)
    _fine_pick(prop.lf, prop.colour, prop.disp, prop.lo, prop.hi, prop.ref_of, prop.shifts, mask, view, by, bx, f,
               rng.random(view.size), ~uni, pix, frac, weight)  # fmt: skip
    n_free = prop.free.sum(axis=1).astype(np.float64)
    q = UNIFORM_SHARE / n_free[view] + (1.0 - UNIFORM_SHARE) * prop.prob[view, block] * frac
    return view * H * W + pix, q, weight


def _uniform_in_blocks(b, view, prop: Proposal, camera, recast_mask, rng) -> np.ndarray:
    """A uniform warped pixel (index within its view) in each block ``b`` of view ``view``, by rejection."""
    H, W, f = camera.height, camera.width, prop.factor
    by, bx = np.divmod(b, prop.blocks[1])
    bh, bw = np.minimum(f, H - by * f), np.minimum(f, W - bx * f)
    pix = np.empty(b.size, np.int64)
    todo = np.arange(b.size)
    for _ in range(64):
        y = by[todo] * f + (rng.random(todo.size) * bh[todo]).astype(np.int64)
        x = bx[todo] * f + (rng.random(todo.size) * bw[todo]).astype(np.int64)
        pix[todo] = y * W + x
        if recast_mask is None:
            return pix
        todo = todo[recast_mask[view[todo], pix[todo]]]
        if not todo.size:
            return pix
    for i in todo:  # nearly all re-cast blocks: enumerate their warped pixels
        ys = np.arange(by[i] * f, by[i] * f + bh[i])
        xs = np.arange(bx[i] * f, bx[i] * f + bw[i])
        cand = (ys[:, None] * W + xs[None, :]).ravel()
        cand = cand[~recast_mask[view[i], cand]]
        pix[i] = cand[rng.integers(cand.size)]
    return pix
