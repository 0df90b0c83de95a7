"""The compiled CPU kernels of layered warping (:mod:`lfnet.synthesis.layered_warp` describes the two methods).

Both write the light field in its final layout ``[V, 3, H, W]`` and share the per-pixel backward read of a pixel's
own layers (:func:`backward_pixel`) and the front-to-back composite of a few sorted reads (:func:`composite`).
"""

from __future__ import annotations

import numba
import numpy as np

from .warp import refined_read

__all__ = ["backward_kernel", "splat_kernel"]

_FASTMATH = {"contract", "arcp", "nsz", "afn", "reassoc"}


@numba.njit(fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False, inline="always")
def backward_pixel(planar, disp, count, x, y, dc, dr, refine_steps, buf):  # pragma: no cover - compiled
    """Backward reads of pixel (x, y)'s own layers (module docstring), composited: ``(r, g, b, transmittance)``."""
    W = disp.shape[2]
    n = max(1, count[y, x])
    for k in range(n):
        sx, sy, dd = refined_read(disp[k], x, y, dc, dr, refine_steps)
        x0 = np.int32(sx)  # not clamped: on the last column/row the fraction is 0 (see warp._store_sample)
        y0 = np.int32(sy)
        fx = sx - np.float32(x0)
        fy = sy - np.float32(y0)
        i = y0 * W + x0
        j = sorted_slot(buf, k, dd)
        for c in range(4):
            r = planar[k, c]
            top = r[i] + (r[i + 1] - r[i]) * fx
            bot = r[i + W] + (r[i + W + 1] - r[i + W]) * fx
            buf[j, 1 + c] = top + (bot - top) * fy
    return composite(buf, n)


@numba.njit(fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False, inline="always")
def sorted_slot(buf, n, key):  # pragma: no cover - compiled
    """Make room for ``key`` in rows ``buf[:n + 1]`` kept in decreasing order of ``buf[:, 0]`` (front, the largest
    disparity, first; equal keys keep their arrival order) and return its row, its key already written."""
    j = n
    while j > 0 and buf[j - 1, 0] < key:
        for c in range(buf.shape[1]):
            buf[j, c] = buf[j - 1, c]
        j -= 1
    buf[j, 0] = key
    return j


@numba.njit(fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False, inline="always")
def composite(buf, n):  # pragma: no cover - compiled
    """Front-to-back over of ``buf[:n]`` rows ``(key, r, g, b, α)``: ``(r, g, b, transmittance)``."""
    cr = 0.0
    cg = 0.0
    cb = 0.0
    trans = 1.0
    for k in range(n):
        cr += trans * buf[k, 1]
        cg += trans * buf[k, 2]
        cb += trans * buf[k, 3]
        trans *= 1.0 - buf[k, 4]
    return cr, cg, cb, trans


@numba.njit(parallel=True, fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False)
def backward_kernel(planar, disp, count, shifts, refine_steps, bg, out, scratch):  # pragma: no cover - compiled
    """planar [K, 4, H·W + W + 1] premultiplied RGBA (zero padded), disp [K, H, W] (filled), count [H, W],
    shifts [V, 2], bg [3] → out [V, 3, H, W]; one job per output row; ``scratch [threads, K, 5]``."""
    H, W = disp.shape[1], disp.shape[2]
    V = shifts.shape[0]
    for job in numba.prange(V * H):
        buf = scratch[numba.get_thread_id()]
        v = job // H
        y = job - v * H
        for x in range(W):
            cr, cg, cb, trans = backward_pixel(planar, disp, count, x, y, shifts[v, 0], shifts[v, 1],
                                                refine_steps, buf)  # fmt: skip
            out[v, 0, y, x] = min(max(cr + trans * bg[0], 0.0), 1.0)
            out[v, 1, y, x] = min(max(cg + trans * bg[1], 0.0), 1.0)
            out[v, 2, y, x] = min(max(cb + trans * bg[2], 0.0), 1.0)


@numba.njit(fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False, inline="always")
def _splat(acc, stamp, ln, i, w, d, lo, hi, src, frag, dmerge):  # pragma: no cover - compiled
    """Add ``w ×`` fragment ``frag = (r, g, b, α)`` of disparity ``d`` (its layer spans ``[lo, hi]``) from reference
    pixel ``src`` to target pixel ``i``: into the entry nearest in disparity whose span, widened by ``dmerge``,
    overlaps the fragment's and that no other layer of ``src`` went into (one ray's layers stay apart); else a new
    entry; else (list full) in place of the farthest entry if the fragment is nearer.
    ``acc[i, e]`` = (Σw, Σw·r, Σw·g, Σw·b, Σw·α, weighted mean d, span low, span high)."""
    n = ln[i]
    best = -1
    gap = np.float32(np.inf)
    far = 0
    for e in range(n):
        m = acc[i, e, 5]
        if stamp[i, e] != src and lo <= acc[i, e, 7] + dmerge and hi >= acc[i, e, 6] - dmerge:
            g = abs(m - d)
            if g < gap:
                gap = g
                best = e
        if m < acc[i, far, 5]:
            far = e
    if best < 0:
        if n < acc.shape[1]:
            best = n
            ln[i] = n + 1
        elif d > acc[i, far, 5]:
            best = far
        else:
            return
        for c in range(5):
            acc[i, best, c] = 0.0
        acc[i, best, 5] = d
        acc[i, best, 6] = lo
        acc[i, best, 7] = hi
    wsum = acc[i, best, 0] + w
    acc[i, best, 0] = wsum
    for c in range(4):
        acc[i, best, 1 + c] += w * frag[c]
    acc[i, best, 5] += (w / wsum) * (d - acc[i, best, 5])
    acc[i, best, 6] = min(acc[i, best, 6], lo)
    acc[i, best, 7] = max(acc[i, best, 7], hi)
    stamp[i, best] = src


@numba.njit(parallel=True, fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False)
def splat_kernel(planar, disp, count, shifts, refine_steps, bg, span, dmerge, out, accs, stamps, lens, scratch):
    """Forward splatting of the layers (:func:`lfnet.synthesis.layered_warp.warp_layers`, ``method="splat"``), one
    job per view.

    Every layer of every reference pixel lands at ``s − d·Δ`` and is splatted bilinearly onto the 2×2 target
    pixels around it. At a target pixel, fragments of one surface (disparity spans ``span [K, 2, H, W]`` = (far,
    near) that overlap, widened by ``dmerge``) are averaged into one entry, weighted by their splat weights;
    different layers of one reference ray never share an entry. The entries, each at full coverage once its
    weights sum to 1 (less at a silhouette's edge), are composited front (largest disparity) first. A pixel
    nothing lands on reads its own layers backwards (the backward rule, with ``refine_steps``) unless its own ray
    met nothing (background).
    """  # pragma: no cover - compiled
    H, W = disp.shape[1], disp.shape[2]
    V = shifts.shape[0]
    for v in numba.prange(V):
        tid = numba.get_thread_id()
        acc, stamp, ln, buf = accs[tid], stamps[tid], lens[tid], scratch[tid]
        dc, dr = shifts[v, 0], shifts[v, 1]
        if dc == 0 and dr == 0:  # the reference view: its own layers, exactly
            for y in range(H):
                for x in range(W):
                    cr, cg, cb, trans = backward_pixel(planar, disp, count, x, y, dc, dr, 0, buf)
                    out[v, 0, y, x] = min(max(cr + trans * bg[0], 0.0), 1.0)
                    out[v, 1, y, x] = min(max(cg + trans * bg[1], 0.0), 1.0)
                    out[v, 2, y, x] = min(max(cb + trans * bg[2], 0.0), 1.0)
            continue
        ln[:] = 0
        frag = np.empty(4, np.float32)
        for sy in range(H):  # splat
            for sx in range(W):
                src = sy * W + sx
                for k in range(count[sy, sx]):
                    d = disp[k, sy, sx]
                    lo = min(span[k, 0, sy, sx], d)
                    hi = max(span[k, 1, sy, sx], d)
                    for c in range(4):
                        frag[c] = planar[k, c, src]
                    tx = np.float32(sx) - d * dc  # where it lands; its 2×2 bilinear footprint, unrolled
                    ty = np.float32(sy) - d * dr
                    # floor by truncating a shifted value (landings lie within a few pixels of the image; numba's
                    # math.floor here cost a third of the kernel)
                    x0 = np.int32(tx + np.float32(4096.0)) - 4096
                    y0 = np.int32(ty + np.float32(4096.0)) - 4096
                    fx = tx - np.float32(x0)
                    fy = ty - np.float32(y0)
                    gx = np.float32(1.0) - fx
                    gy = np.float32(1.0) - fy
                    inx0 = 0 <= x0 < W
                    inx1 = 0 <= x0 + 1 < W
                    if 0 <= y0 < H:
                        i = y0 * W + x0
                        if inx0 and gx * gy > 1e-6:
                            _splat(acc, stamp, ln, i, gx * gy, d, lo, hi, src, frag, dmerge)
                        if inx1 and fx * gy > 1e-6:
                            _splat(acc, stamp, ln, i + 1, fx * gy, d, lo, hi, src, frag, dmerge)
                    if 0 <= y0 + 1 < H:
                        i = (y0 + 1) * W + x0
                        if inx0 and gx * fy > 1e-6:
                            _splat(acc, stamp, ln, i, gx * fy, d, lo, hi, src, frag, dmerge)
                        if inx1 and fx * fy > 1e-6:
                            _splat(acc, stamp, ln, i + 1, fx * fy, d, lo, hi, src, frag, dmerge)
        for y in range(H):  # composite
            for x in range(W):
                i = y * W + x
                n = ln[i]
                if n == 0:
                    if count[y, x] == 0:
                        cr, cg, cb, trans = 0.0, 0.0, 0.0, 1.0
                    else:
                        cr, cg, cb, trans = backward_pixel(planar, disp, count, x, y, dc, dr, refine_steps, buf)
                else:
                    for e in range(n):
                        wsum = acc[i, e, 0]
                        d = acc[i, e, 5]
                        cov = min(wsum, 1.0) / wsum  # the average, at the coverage its weights reach
                        j = sorted_slot(buf, e, d)
                        for c in range(4):
                            buf[j, 1 + c] = acc[i, e, 1 + c] * cov
                    cr, cg, cb, trans = composite(buf, n)
                out[v, 0, y, x] = min(max(cr + trans * bg[0], 0.0), 1.0)
                out[v, 1, y, x] = min(max(cg + trans * bg[1], 0.0), 1.0)
                out[v, 2, y, x] = min(max(cb + trans * bg[2], 0.0), 1.0)
