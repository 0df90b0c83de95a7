"""Backward warping of one reference view to every view of a light-field grid.

Convention (DESIGN §3, ``docs/conventions.md``):
    ``novel(x, y) = ref(x + d·(col − c_ref), y + d·(row − r_ref))`` — bilinear, with coordinates outside the
    image clamped to the border (the border is stretched, as the paper does). ``d`` is the reference disparity
    (pixels per grid step, positive in front of the convergence plane) read at the novel pixel — the paper's
    approximation — or, with ``refine_steps > 0``, at the fixed point ``x_ref = x + d(x_ref)·Δ``.
    Coordinates are pixel indices (pixel centres at integer + 0.5 in continuous pixel units; the half
    cancels in the shift), so ``align_corners=True`` in the normalised form.

Two implementations with the same output: a kornia ``remap`` path (CUDA, autograd, and the reference) that
samples all views from one tall sampling map, and a compiled CPU kernel that writes the light field in its
final layout directly. ``backend="auto"`` uses the kernel on the CPU unless gradients are needed.
"""

from __future__ import annotations

import numba
import numpy as np
import torch

from lfnet.lightfield import view_offsets

__all__ = ["WARP_BACKENDS", "warp_light_field"]

WARP_BACKENDS = ("auto", "kornia", "numba")


def _check(ref: torch.Tensor, disparity: torch.Tensor) -> None:
    if ref.ndim != 4:
        raise ValueError(f"ref must be [B, C, H, W]; got shape {tuple(ref.shape)}")
    B, _, H, W = ref.shape
    if disparity.shape != (B, 1, H, W):
        raise ValueError(f"disparity must be [B, 1, H, W] = {(B, 1, H, W)}; got {tuple(disparity.shape)}")
    if not ref.is_floating_point() or not disparity.is_floating_point():
        raise ValueError(f"ref and disparity must be floating point; got {ref.dtype}, {disparity.dtype}")


_BASE_CACHE: dict[tuple, torch.Tensor] = {}


def _base_grid(H: int, W: int, device, dtype) -> torch.Tensor:
    """Pixel-index meshgrid ``[1, H, W, 2]`` (x, y), built once per size/device/dtype."""
    key = (H, W, str(device), dtype)
    if key not in _BASE_CACHE:
        if len(_BASE_CACHE) > 16:
            _BASE_CACHE.clear()
        from kornia.geometry import create_meshgrid  # (kornia's import costs 0.5 s: only the kornia path loads it)

        _BASE_CACHE[key] = create_meshgrid(H, W, normalized_coordinates=False, device=device, dtype=dtype)
    return _BASE_CACHE[key]


def _warp_kornia(ref, disparity, shifts, refine_steps):
    from kornia.geometry.transform import remap

    B, C, H, W = ref.shape
    V = shifts.shape[0]
    base = _base_grid(H, W, ref.device, ref.dtype)  # [1, H, W, 2]
    s = shifts.to(ref)[None, :, None, None, :]  # [1, V, 1, 1, 2]
    d = disparity.reshape(B, 1, H, W, 1)
    coords = base[:, None] + d * s  # [B, V, H, W, 2]: the paper's one-read approximation
    for _ in range(refine_steps):
        # read the disparity where the current estimate lands in the reference view
        dv = remap(disparity, *_tall(coords), mode="bilinear", padding_mode="border", align_corners=True)
        coords = base[:, None] + dv.reshape(B, V, H, W, 1) * s
    out = remap(ref, *_tall(coords), mode="bilinear", padding_mode="border", align_corners=True)
    # [B, C, V·H, W] -> [B, V, C, H, W]: all views were sampled from one tall map in one call
    return out.reshape(B, C, V, H, W).permute(0, 2, 1, 3, 4)


def _tall(coords: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    B, V, H, W, _ = coords.shape
    c = coords.reshape(B, V * H, W, 2)
    return c[..., 0], c[..., 1]


_FASTMATH = {"contract", "arcp", "nsz", "afn", "reassoc"}  # no nnan/ninf: inputs are finite by contract


@numba.njit(fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False, inline="always")
def _gather_rows(ref_b, out_bv, y, idx, fxs, fys, W):  # pragma: no cover - compiled
    """Pass 2: bilinear gathers of every channel of one output row from precomputed indices/fractions."""
    for c in range(ref_b.shape[0]):
        r = ref_b[c]
        o = out_bv[c, y]
        for x in range(W):
            i = idx[x]
            top = r[i] + (r[i + 1] - r[i]) * fxs[x]
            bot = r[i + W] + (r[i + W + 1] - r[i + W]) * fxs[x]
            o[x] = top + (bot - top) * fys[x]


@numba.njit(fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False, inline="always")
def _store_sample(x, sx, sy, W, H, idx, fxs, fys):  # pragma: no cover - compiled
    """Pass 1's output for pixel ``x``: the flat index of the top-left tap and the two bilinear fractions.

    ``x0 = floor(sx)`` is not clamped to ``W − 2``: on the last column or row the fraction is exactly 0, so the
    sample is exactly the pixel (a zero shift is an exact copy on any CPU, whatever FMA contraction does to
    ``a + (b − a)·1``); the extra tap reads the next row or the zero padding behind the image, weighted by 0.
    """
    x0 = np.int32(sx)
    y0 = np.int32(sy)
    fxs[x] = sx - np.float32(x0)
    fys[x] = sy - np.float32(y0)
    idx[x] = y0 * W + x0


@numba.njit(parallel=True, fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False)
def _warp_kernel(ref, disp, shifts, out, buf_i, buf_f):  # pragma: no cover - compiled
    """ref [B, C, H·W + W + 1] float32 (zero padded), disp [B, H, W], shifts [V, 2] → out [B, V, C, H, W]; H, W ≥ 2.

    One job per output row: pass 1 turns every pixel's shifted position into a flat index and two
    fractions (per-thread scratch rows ``buf_i``, ``buf_f``), pass 2 gathers each channel from them. Splitting
    the passes keeps both inner loops short and branch-free: ~1.5× faster than one fused loop here.
    """
    B = ref.shape[0]
    H, W = disp.shape[1], disp.shape[2]
    V = shifts.shape[0]
    zero = np.float32(0.0)
    wmax = np.float32(W - 1)
    hmax = np.float32(H - 1)
    for job in numba.prange(B * V * H):
        tid = numba.get_thread_id()
        idx, fxs, fys = buf_i[tid], buf_f[tid, 0], buf_f[tid, 1]
        b = job // (V * H)
        v = (job - b * V * H) // H
        y = job - b * V * H - v * H
        dc, dr = shifts[v, 0], shifts[v, 1]
        yf = np.float32(y)
        drow = disp[b, y]
        for x in range(W):
            dd = drow[x]
            sx = min(max(np.float32(x) + dd * dc, zero), wmax)
            sy = min(max(yf + dd * dr, zero), hmax)
            _store_sample(x, sx, sy, W, H, idx, fxs, fys)
        _gather_rows(ref[b], out[b, v], y, idx, fxs, fys, W)


@numba.njit(fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False, inline="always")
def bilinear_at(img, sx, sy):  # pragma: no cover - compiled
    """``img [H, W]`` read bilinearly at ``(sx, sy)``, already clamped inside the image (H, W ≥ 2)."""
    H, W = img.shape
    x0 = min(np.int32(sx), W - 2)
    y0 = min(np.int32(sy), H - 2)
    fx = sx - np.float32(x0)
    fy = sy - np.float32(y0)
    top = img[y0, x0] + (img[y0, x0 + 1] - img[y0, x0]) * fx
    bot = img[y0 + 1, x0] + (img[y0 + 1, x0 + 1] - img[y0 + 1, x0]) * fx
    return top + (bot - top) * fy


@numba.njit(fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False, inline="always")
def refined_read(dmap, x, y, dc, dr, refine_steps):  # pragma: no cover - compiled
    """Where pixel ``(x, y)`` of the view at offset ``(dc, dr)`` reads the reference: ``x + d·Δ`` with ``d`` read at
    the pixel, then ``refine_steps`` times at the estimate (the fixed point ``x_ref = x + d(x_ref)·Δ``), clamped to
    the image. Returns ``(sx, sy, d)``, ``d`` the disparity that placed the read."""
    H, W = dmap.shape
    zero = np.float32(0.0)
    wmax = np.float32(W - 1)
    hmax = np.float32(H - 1)
    xf = np.float32(x)
    yf = np.float32(y)
    dd = dmap[y, x]
    sx = min(max(xf + dd * dc, zero), wmax)
    sy = min(max(yf + dd * dr, zero), hmax)
    for _ in range(refine_steps):  # read the disparity where the estimate lands, again
        dd = bilinear_at(dmap, sx, sy)
        sx = min(max(xf + dd * dc, zero), wmax)
        sy = min(max(yf + dd * dr, zero), hmax)
    return sx, sy, dd


@numba.njit(parallel=True, fastmath=_FASTMATH, cache=True, error_model="numpy", boundscheck=False)
def _warp_kernel_refined(ref, disp, shifts, refine_steps, out, buf_i, buf_f):  # pragma: no cover - compiled
    """As :func:`_warp_kernel`, with ``refine_steps`` fixed-point iterations ``x_ref = x + d(x_ref)·Δ``.

    Kept apart from the plain kernel on purpose: the refinement loop keeps pass 1 from vectorising, and this
    kernel with ``refine_steps=0`` is ~1.4× slower than the plain one (18.9 vs 25.9 ms, 256², 8×8, 2 cores).
    """
    B = ref.shape[0]
    H, W = disp.shape[1], disp.shape[2]
    V = shifts.shape[0]
    for job in numba.prange(B * V * H):
        tid = numba.get_thread_id()
        idx, fxs, fys = buf_i[tid], buf_f[tid, 0], buf_f[tid, 1]
        b = job // (V * H)
        v = (job - b * V * H) // H
        y = job - b * V * H - v * H
        dc, dr = shifts[v, 0], shifts[v, 1]
        dmap = disp[b]
        for x in range(W):
            sx, sy, _ = refined_read(dmap, x, y, dc, dr, refine_steps)
            _store_sample(x, sx, sy, W, H, idx, fxs, fys)
        _gather_rows(ref[b], out[b, v], y, idx, fxs, fys, W)


def _warp_numba(ref, disparity, shifts, refine_steps, out=None):
    B, C, H, W = ref.shape
    V = shifts.shape[0]
    # one padding row (+1) behind each channel for the zero-weight taps of the last row and column
    planar = np.zeros((B, C, H * W + W + 1), np.float32)
    planar[:, :, : H * W] = ref.detach().reshape(B, C, H * W).numpy()
    disp = np.ascontiguousarray(disparity.detach()[:, 0].numpy(), dtype=np.float32)
    if out is None:
        out = torch.empty(B, V, C, H, W, dtype=torch.float32)
    elif out.shape != (B, V, C, H, W) or out.dtype != torch.float32 or not out.is_contiguous():
        raise ValueError(f"out must be a contiguous float32 tensor of shape {(B, V, C, H, W)}; got {tuple(out.shape)}")
    n = numba.get_num_threads()
    buf_i = np.empty((n, W), np.int32)
    buf_f = np.empty((n, 2, W), np.float32)
    table = shifts.numpy().astype(np.float32)
    if refine_steps:
        _warp_kernel_refined(planar, disp, table, int(refine_steps), out.numpy(), buf_i, buf_f)
    else:
        _warp_kernel(planar, disp, table, out.numpy(), buf_i, buf_f)
    return out if ref.dtype == torch.float32 else out.to(ref.dtype)


def warp_light_field(
    ref: torch.Tensor,
    disparity: torch.Tensor,
    grid=(8, 8),
    ref_index=None,
    refine_steps: int = 0,
    backend: str = "auto",
    out: torch.Tensor | None = None,
    views=None,
) -> torch.Tensor:
    """Warp reference views to every view of the grid (or to ``views`` of it) in one batched call.

    Args:
        ref: ``[B, C, H, W]`` reference views.
        disparity: ``[B, 1, H, W]`` disparity of the reference view, pixels per grid step.
        grid: ``(rows, cols)``.
        ref_index: ``(row, col)`` of the reference view; default ``(rows // 2, cols // 2)``.
        refine_steps: fixed-point iterations ``x_ref = x + D(x_ref)·Δ`` (0: the paper's single read).
        backend: ``"kornia"`` (any device, differentiable), ``"numba"`` (CPU kernel) or ``"auto"``.
        out: optional preallocated ``[B, V, C, H, W]`` float32 CPU tensor for the numba backend.
        views: the target views' indices (``V`` of them, in that order); default every view of the grid.

    Returns:
        ``[B, V, C, H, W]`` (for kornia a permuted view of a ``[B, C, V, H, W]`` buffer).

    Convention:
        view ``i = row·cols + col``; the shift for view ``i`` is ``d·(col − c_ref, row − r_ref)``, so content in
        front of the convergence plane (``d > 0``) moves *left* in views right of the reference.

    >>> ref = torch.zeros(1, 1, 1, 5); ref[..., 2] = 1.0
    >>> warp_light_field(ref, torch.ones(1, 1, 1, 5), grid=(1, 3))[0, :, 0, 0].tolist()
    [[0.0, 0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0]]
    """
    _check(ref, disparity)
    if backend not in WARP_BACKENDS:
        raise ValueError(f"backend must be one of {WARP_BACKENDS}; got {backend!r}")
    if refine_steps < 0:
        raise ValueError(f"refine_steps must be >= 0; got {refine_steps}")
    shifts = view_offsets(grid, ref_index)  # [V, 2] of (Δcol, Δrow); checks the grid
    if views is not None:
        idx = torch.as_tensor(list(views), dtype=torch.int64)
        if idx.numel() and (int(idx.min()) < 0 or int(idx.max()) >= shifts.shape[0]):
            raise ValueError(f"views must lie in [0, {shifts.shape[0]}); got {idx.tolist()}")
        shifts = shifts[idx]
    needs_grad = torch.is_grad_enabled() and (ref.requires_grad or disparity.requires_grad)
    if backend == "auto":
        cpu_ok = ref.device.type == "cpu" and ref.dtype == torch.float32 and min(ref.shape[-2:]) >= 2
        backend = "numba" if cpu_ok and not needs_grad else "kornia"
    if backend == "numba":
        if ref.device.type != "cpu" or min(ref.shape[-2:]) < 2:
            raise ValueError("the numba warp needs CPU tensors of at least 2×2 pixels; use backend='kornia'")
        return _warp_numba(ref, disparity, shifts, refine_steps, out)
    return _warp_kornia(ref, disparity, shifts, refine_steps)
