"""Layered warping: the depth layers of the reference view (:mod:`lfnet.render.layers`) moved to every view, each
by its own disparity, and composited front to back there.

Two methods (``LayerSettings.warp``), both measured in ``docs/benchmarks.md``:

``splat`` (the default)
    Forward splatting. Every layer of every reference pixel ``s`` lands at ``s − d·Δ`` in view ``Δ`` and is
    splatted bilinearly onto the 2×2 pixels around it. At a target pixel, fragments of one surface — layers whose
    disparity spans (near to far, widened by ``merge_px``) overlap — are averaged into one entry by their splat
    weights (a surface that stretches still covers its pixels fully); two layers of one reference ray never share
    an entry. The entries are composited front (largest disparity) first, over the background, so whatever the
    front layers leave uncovered shows what the back ones hold, each at its own place. A pixel nothing lands on is
    a disocclusion: it reads its own layers backwards (the rule below, with ``refine_steps``), or shows the
    background where its own reference ray met nothing. Its cost grows with the layers the rays hold (an opaque
    ray splats one), and it fixes silhouettes too: the target pixel no longer reads the background's disparity
    beside an edge that moves over it.
``backward``
    Layer ``k`` is read at ``x + d_k(x)·Δ`` (the single-depth warp's rule, :mod:`lfnet.synthesis.warp`, with its
    optional fixed-point refinement on ``d_k``), bilinear in premultiplied colour and opacity, for every layer slot
    used within reach of ``x`` (the largest shift), and the reads are composited in the order of the disparity that
    placed them. A slot a ray does not use takes the disparity of the ray's last layer (a ray that met nothing:
    the single-depth disparity). Cheaper per pixel and differentiable (kornia path), but a layer slot means
    different surfaces in neighbouring rays, so where the layering changes between pixels it reads the wrong
    surface, and it keeps the backward warp's silhouette error. Measured (``docs/benchmarks.md``, 256², K = 4):
    +1.1 dB over single depth on ``head_mixed`` (``splat``: +3.1) and nothing on the opaque head and heart
    (``splat``: +4 to +17 dB); on the two-slab test it removes 18 % of the single-depth MSE, ``splat`` 54 %.

The splat runs in the compiled CPU kernel (:mod:`lfnet.synthesis.layer_kernels`); on a CUDA device its inputs go
to the host and the light field comes back. The backward method also runs on kornia's ``remap`` on any device.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import torch
import torch.nn.functional as F

from lfnet.lightfield import view_offsets
from lfnet.render.layers import Layers
from lfnet.synthesis.disparity import eye_to_disparity

from .layer_kernels import backward_kernel, splat_kernel

__all__ = ["LAYER_WARPS", "layer_disparities", "warp_layers"]

#: the layered-warp methods (module docstring)
LAYER_WARPS = ("splat", "backward")


def layer_disparities(layers: Layers, fallback: torch.Tensor, camera) -> tuple[torch.Tensor, torch.Tensor]:
    """The disparities of a reference view's layers, from their linear eye depths (no Z-buffer round trip).

    Returns:
        ``(disparity [K, 1, H, W], span [K, 2, H, W])``: each layer's disparity, an unused slot ``k ≥ n`` taking
        slot ``n − 1``'s (a ray with no layer: ``fallback [1, H, W]``, the single-depth disparity, in every slot);
        and each layer's disparity at its far and near end (unused slots: their filled disparity at both).
        Computed in numpy: a few element-wise passes, which as torch calls would each wake its thread pool
        (~100 ms on 2 busy cores).
    """
    count = layers.count[0, 0].cpu().numpy()  # [H, W]
    K = layers.max_layers
    used = np.arange(K)[:, None, None] < count[None]  # [K, H, W]

    def disp(z):  # eye depth → disparity where a slot is used (1.0 elsewhere: replaced below)
        return eye_to_disparity(np.where(used, z[:, 0].cpu().numpy(), 1.0), camera).astype(np.float32)

    d = disp(layers.depth[0])
    last = np.clip(count, 1, K) - 1
    filled = np.take_along_axis(d, np.minimum(np.arange(K)[:, None, None], last[None]), axis=0)
    filled = np.where(count[None] > 0, filled, fallback[0].cpu().numpy()[None]).astype(np.float32)
    span = np.stack([np.where(used, disp(layers.far[0]), filled), np.where(used, disp(layers.near[0]), filled)], 1)
    dev = fallback.device
    return torch.from_numpy(filled[:, None]).to(dev), torch.from_numpy(np.ascontiguousarray(span)).to(dev)


def _reach_count(count: torch.Tensor, disparity: torch.Tensor, shifts: torch.Tensor) -> torch.Tensor:
    """``[1, H, W]``: the most layers any reference pixel within the largest shift of each pixel holds (the slots
    the backward method reads there)."""
    reach = int(math.ceil(float(disparity.abs().max()) * float(shifts.abs().max()))) if disparity.numel() else 0
    if reach == 0:
        return count.clamp(min=1)
    k = 2 * reach + 1
    wide = F.max_pool2d(count.to(torch.float32)[None], k, stride=1, padding=reach)[0]
    return wide.to(count.dtype).clamp(min=1)


def _numba_inputs(rgba, disp, count, shifts, refine_steps, background):
    K, _, H, W = rgba.shape
    planar = np.zeros((K, 4, H * W + W + 1), np.float32)  # zero padding behind for the zero-weight taps
    planar[:, :, : H * W] = rgba.detach().reshape(K, 4, H * W).cpu().numpy()
    return (planar, np.ascontiguousarray(disp[:, 0].detach().cpu().numpy(), dtype=np.float32),
            np.ascontiguousarray(count[0].cpu().numpy(), dtype=np.int32), shifts.numpy().astype(np.float32),
            int(refine_steps), np.asarray(background, np.float64))  # fmt: skip


def _warp_backward_torch(rgba, disp, count, shifts, refine_steps, background):
    """The backward method with kornia's ``remap`` (all layers and views in one call), sorted with torch."""
    from kornia.geometry import create_meshgrid
    from kornia.geometry.transform import remap

    K, _, H, W = rgba.shape
    V = shifts.shape[0]
    base = create_meshgrid(H, W, normalized_coordinates=False, device=rgba.device, dtype=rgba.dtype)  # [1, H, W, 2]
    s = shifts.to(rgba)[None, :, None, None, :]  # [1, V, 1, 1, 2]
    dd = disp.reshape(K, 1, H, W, 1).expand(K, V, H, W, 1)
    coords = base[:, None] + dd * s
    for _ in range(refine_steps):  # border padding: a read outside the image is a clamped read, as in the kernel
        c = coords.reshape(K, V * H, W, 2)
        dd = remap(disp, c[..., 0], c[..., 1], mode="bilinear", padding_mode="border",
                   align_corners=True).reshape(K, V, H, W, 1)  # fmt: skip
        coords = base[:, None] + dd * s
    c = coords.reshape(K, V * H, W, 2)
    read = remap(rgba, c[..., 0], c[..., 1], mode="bilinear", padding_mode="border", align_corners=True)
    read = read.reshape(K, 4, V, H, W).permute(2, 0, 1, 3, 4)  # [V, K, 4, H, W]
    key = dd[..., 0].permute(1, 0, 2, 3)[:, :, None]  # [V, K, 1, H, W]
    used = torch.arange(K, device=rgba.device).reshape(1, K, 1, 1, 1) < count[None]
    key = torch.where(used, key, torch.full_like(key, -torch.inf))
    order = torch.sort(key, dim=1, descending=True, stable=True).indices
    read = read.gather(1, order.expand(-1, -1, 4, -1, -1))
    used = used.expand(V, -1, -1, -1, -1).gather(1, order)
    colour = torch.where(used, read[:, :, :3], torch.zeros_like(read[:, :, :3]))
    alpha = torch.where(used, read[:, :, 3:], torch.zeros_like(read[:, :, 3:]))
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[:, :1]), 1.0 - alpha], dim=1), dim=1)
    bg = torch.as_tensor(background, dtype=rgba.dtype, device=rgba.device).reshape(1, 3, 1, 1)
    return ((trans[:, :-1] * colour).sum(1) + trans[:, -1] * bg).clamp(0.0, 1.0)


def warp_layers(
    layers: Layers,
    disparity: torch.Tensor,
    grid,
    ref_index=None,
    refine_steps: int = 0,
    background=(0.0, 0.0, 0.0),
    *,
    method: str = "splat",
    span: torch.Tensor | None = None,
    merge: float = 0.0,
    backend: str = "auto",
) -> torch.Tensor:
    """Warp the layers of one reference view to every view of ``grid`` and composite them (module docstring).

    Args:
        layers: the reference view's layers (``V = 1``; :class:`lfnet.render.layers.Layers`).
        disparity: ``[K, 1, H, W]`` each layer's disparity, unused slots filled (:func:`layer_disparities`).
        grid, ref_index, refine_steps: as :func:`lfnet.synthesis.warp.warp_light_field` (refinement applies to the
            backward reads: all of them, or the splat's disocclusions).
        background: the colour behind the last layer.
        method: ``"splat"`` or ``"backward"``.
        span: ``[K, 2, H, W]`` the layers' far and near disparity (:func:`layer_disparities`; ``splat`` only;
            default: the disparity at both ends).
        merge: how far (disparity per grid step) two fragments' spans may lie apart and still be one surface.
        backend: ``"numba"`` (CPU kernels), ``"kornia"`` (``backward`` only, any device) or ``"auto"``.

    Returns:
        ``[V, 3, H, W]`` float32 in [0, 1], on the layers' device.
    """
    if method not in LAYER_WARPS:
        raise ValueError(f"layer warp must be one of {LAYER_WARPS}; got {method!r}")
    if backend not in ("auto", "numba", "kornia"):
        raise ValueError(f"backend must be 'auto', 'numba' or 'kornia'; got {backend!r}")
    if refine_steps < 0:
        raise ValueError(f"refine_steps must be >= 0; got {refine_steps}")
    rgba = torch.cat([layers.colour[0], layers.alpha[0]], dim=1).to(torch.float32)  # [K, 4, H, W]
    K, _, H, W = rgba.shape
    if disparity.shape != (K, 1, H, W):
        raise ValueError(f"disparity must be [K, 1, H, W] = {(K, 1, H, W)}; got {tuple(disparity.shape)}")
    if min(H, W) < 2:
        raise ValueError(f"layered warping needs views of at least 2×2 pixels; got {H}×{W}")
    disparity = disparity.to(torch.float32)
    shifts = view_offsets(grid, ref_index)
    count = layers.count[0]
    device = rgba.device
    if method == "backward":
        wide = _reach_count(count, disparity, shifts)
        if backend == "kornia" or (backend == "auto" and device.type != "cpu"):
            return _warp_backward_torch(rgba, disparity, wide, shifts, refine_steps, background)
        args = _numba_inputs(rgba, disparity, wide, shifts, refine_steps, background)
        out = np.empty((shifts.shape[0], 3, H, W), np.float32)
        backward_kernel(*args, out, np.empty((numba.get_num_threads(), K, 5), np.float32))
        return torch.from_numpy(out).to(device)
    if backend == "kornia":
        raise ValueError("the splat layer warp runs in the numba kernel only; use backend='auto' or 'numba'")
    if span is None:
        span = torch.cat([disparity, disparity], dim=1)
    if span.shape != (K, 2, H, W):
        raise ValueError(f"span must be [K, 2, H, W] = {(K, 2, H, W)}; got {tuple(span.shape)}")
    args = _numba_inputs(rgba, disparity, count, shifts, refine_steps, background)
    threads = numba.get_num_threads()
    out = np.empty((shifts.shape[0], 3, H, W), np.float32)
    # per thread: each target pixel's entries (Σw, Σw·rgba, Σw·d, span low, span high), their source stamps, count
    entries = np.empty((threads, H * W, K, 8), np.float32)
    stamps = np.empty((threads, H * W, K), np.int32)
    lens = np.zeros((threads, H * W), np.int8)
    span_np = np.ascontiguousarray(span.detach().cpu().numpy(), dtype=np.float32)
    splat_kernel(*args, span_np, float(merge), out, entries, stamps, lens, np.empty((threads, K, 5), np.float32))
    return torch.from_numpy(out).to(device)
