"""The torch marcher: ``grid_sample`` over blocks of samples for all rays at once (CPU or CUDA).

Same semantics as the compiled kernel (:mod:`lfnet.render.numba_marcher`): the fixed sample lattice
``t_k = (k + j)·Δs``, opacity-corrected TF lookup (or the pre-integrated segment table), front-to-back
compositing, every heuristic in the same pass. Rays are processed in chunks sized to a memory budget; within
a chunk, each iteration fetches ``samples_per_block`` samples of every live ray, and rays that are done
(opacity reached the termination threshold or the lattice ran out) are compacted away before the next
iteration.

One iteration is three functions joined by :class:`~lfnet.render.torch_parts.RaySamples` (STYLE §4), in
:mod:`lfnet.render.torch_parts`:

    :func:`~lfnet.render.torch_parts.sample_block` (lattice → positions) →
    :func:`~lfnet.render.torch_parts.query_volume` (positions → opacity and colour per sample or slab) →
    :func:`~lfnet.render.torch_parts.composite_block` (front to back, early termination) +
    :class:`~lfnet.render.torch_heuristics.HeuristicTracker` (the depth heuristics).

This module is the driver: the rays of each chunk, the loop over blocks and the outputs.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from lfnet.camera import LightFieldCamera

from .prepare import MarchInputs, jitter_offsets
from .settings import RenderSettings
from .torch_heuristics import HeuristicTracker
from .torch_layers import LayerTracker

# the parts of one iteration live in torch_parts, the heuristics in torch_heuristics (issue #39); their names here
# stay importable
from .torch_parts import (  # noqa: F401
    Composited,
    LiveRays,
    RaySamples,
    VolumeFields,
    composite_block,
    query_volume,
    sample_block,
)

__all__ = ["HeuristicTracker", "RaySamples", "composite_block", "march_torch", "query_volume", "sample_block"]

_DTYPES = {
    "float32": torch.float32,
    "float16": torch.float16,
    "bfloat16": torch.bfloat16,
    "float64": torch.float64,
}


def _slab(o, d, lo, hi, t0, t1):
    """Clip ``[t0, t1]`` to the ray's passage through the slab ``lo ≤ o + t·d ≤ hi`` (per axis)."""
    small = d.abs() < 1e-15
    safe = torch.where(small, torch.ones_like(d), d)
    a = (lo - o) / safe
    b = (hi - o) / safe
    tn = torch.minimum(a, b)
    tf = torch.maximum(a, b)
    outside = small & ((o < lo) | (o > hi))
    tn = torch.where(small, torch.full_like(tn, -math.inf), tn)
    tf = torch.where(small, torch.full_like(tf, math.inf), tf)
    t0 = torch.maximum(t0, tn)
    t1 = torch.minimum(t1, tf)
    t1 = torch.where(outside, torch.full_like(t1, -math.inf), t1)
    return t0, t1


def _intensities(inputs: MarchInputs, device, sdtype) -> torch.Tensor:
    """The intensities as a ``sdtype`` tensor on ``device``: a compact volume's levels times their scale."""
    if inputs.scale == 1.0 and inputs.volume.dtype != np.uint16:
        return torch.as_tensor(inputs.volume, device=device).to(sdtype)
    levels = torch.from_numpy(inputs.volume.astype(np.int32)).to(device)
    return (levels.to(torch.float64 if sdtype == torch.float64 else torch.float32) * inputs.scale).to(sdtype)


def _volume_fields(inputs: MarchInputs, settings: RenderSettings, device, sdtype, cdtype) -> VolumeFields:
    shading = settings.shading
    light = None
    if shading is not None and shading.light is not None:
        light = torch.as_tensor(np.asarray(shading.light) / np.linalg.norm(shading.light), dtype=cdtype,
                                device=device)  # fmt: skip
    preint = centroid = None
    if inputs.preint is not None:
        preint = torch.as_tensor(inputs.preint, device=device).to(cdtype).reshape(-1, 4)
    if inputs.centroid is not None:
        centroid = torch.as_tensor(inputs.centroid, device=device).to(cdtype).reshape(-1, 1)
    return VolumeFields(
        volume=_intensities(inputs, device, sdtype)[None, None],
        gradient=None if shading is None else torch.as_tensor(inputs.dense_gradient(), device=device).to(sdtype)[None],
        lut=torch.as_tensor(inputs.lut, device=device).to(cdtype),
        preint=preint,
        centroid=centroid,
        box_min=torch.as_tensor(inputs.box_min, dtype=cdtype, device=device),
        # world → grid_sample's normalised coordinates (align_corners=True: -1 and 1 are the end voxel centres)
        to_norm=torch.as_tensor(2.0 / (inputs.box_max - inputs.box_min), dtype=cdtype, device=device),
        shading=shading,
        light=light,
    )


def march_torch(
    inputs: MarchInputs,
    camera: LightFieldCamera,
    views: list[int],
    settings: RenderSettings,
    device: torch.device | str = "cpu",
    pixels: torch.Tensor | None = None,
    layers: tuple[int, float, float, float] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None]:
    """March every pixel of ``views``, or only ``pixels`` (flat indices ``k·H·W + y·W + x`` into ``views``: the
    same rays, offsets and termination as in the full render; outputs ``[N, 3, 1, 1]`` etc. in their order).

    ``layers``: ``(K, inverse-depth tolerance, stop opacity, min alpha)`` also splits every ray into depth layers
    (:mod:`lfnet.render.layers`, :class:`lfnet.render.torch_layers.LayerTracker`).

    Returns:
        ``(rgb [V, 3, H, W] float32 over the background, alpha [V, 1, H, W], eye_depth [6, N], segments)`` on
        ``device`` (eye depth float32, or float64 when ``settings.dtype`` is float64; +inf where a heuristic is
        unmet); ``segments`` is ``(table [N, K + 1, 8], count [N])`` with ``layers``, else ``None``.
    """
    device = torch.device(device)
    sdtype = _DTYPES[settings.dtype]
    cdtype = torch.float64 if sdtype == torch.float64 else torch.float32
    rays = camera.rays(views, device=device, dtype=cdtype)
    offset = torch.zeros(len(rays), dtype=cdtype, device=device)
    if settings.jitter:
        jit = jitter_offsets(settings.jitter_seed, views, camera.height * camera.width)
        offset = torch.as_tensor(jit, dtype=cdtype, device=device)
    if pixels is not None:
        sel = torch.as_tensor(pixels, dtype=torch.long, device=device)
        rays = rays.select(sel)
        offset = offset[sel]
    n = len(rays)
    step = inputs.step
    slabs = inputs.preint is not None
    vis_lo = torch.as_tensor(inputs.visible_min, dtype=cdtype, device=device)
    vis_hi = torch.as_tensor(inputs.visible_max, dtype=cdtype, device=device)
    t0, t1 = rays.t_min.clone(), rays.t_max.clone()
    if slabs:  # slab ends are read inside the box and the near (clip) / far range only
        box_lo = torch.as_tensor(inputs.box_min, dtype=cdtype, device=device)
        box_hi = torch.as_tensor(inputs.box_max, dtype=cdtype, device=device)
        for ax in range(3):
            t0, t1 = _slab(rays.origins[:, ax], rays.directions[:, ax], box_lo[ax], box_hi[ax], t0, t1)
    t_lo, t_hi = t0, t1
    for ax in range(3):
        t0, t1 = _slab(rays.origins[:, ax], rays.directions[:, ax], vis_lo[ax], vis_hi[ax], t0, t1)
    k_start = torch.ceil(t0 / step - offset)
    k_end = torch.floor(t1 / step - offset)
    hit = (t1 >= t0) & (k_end >= k_start)
    fields_ = _volume_fields(inputs, settings, device, sdtype, cdtype)
    term = settings.termination

    out_rgba = torch.zeros(n, 4, dtype=cdtype, device=device)
    out_depth = torch.full((6, n), math.inf, dtype=cdtype, device=device)
    S = int(settings.samples_per_block)
    bytes_per_ray = S * (8 * 4 + 4 * 16 + (24 if fields_.gradient is not None else 0) + (64 if slabs else 0))
    chunk = max(1024, int(settings.memory_budget_mb * 2**20 / bytes_per_ray))

    seg_table = seg_n = None
    if layers is not None:
        K = int(layers[0])
        seg_table = torch.zeros(n, K + 1, 8, dtype=cdtype, device=device)
        seg_n = torch.zeros(n, dtype=torch.long, device=device)
    live_all = torch.nonzero(hit).flatten()
    for c0 in range(0, live_all.numel(), chunk):
        idx = live_all[c0 : c0 + chunk]
        live = LiveRays(idx, rays.origins[idx], rays.directions[idx], rays.z_per_t[idx], k_start[idx], k_end[idx],
                        offset[idx], t_lo[idx], t_hi[idx])  # fmt: skip
        m = idx.numel()
        acc = torch.zeros(m, dtype=cdtype, device=device)
        col = torch.zeros(m, 3, dtype=cdtype, device=device)
        tracker = HeuristicTracker(m, cdtype, device, settings, inputs.first_hit_alpha)
        gdone = torch.zeros(m, dtype=torch.bool, device=device)  # colour and heuristics stopped (layers go on)
        lt = None if layers is None else LayerTracker(m, K, *layers[1:], dtype=cdtype, device=device)
        while live.idx.numel() > 0:
            samples = sample_block(live, S, step, slabs)
            alpha, colour = query_volume(samples, fields_, cdtype)
            comp = composite_block(acc, alpha, colour, samples.valid & ~gdone[:, None], term)
            tracker.update(samples, comp, alpha)
            if lt is not None:
                lt.update(alpha, colour, samples.z)
            col = col + comp.colour
            acc = comp.acc
            gdone = gdone | comp.terminated
            live.k_cur = live.k_cur + S
            done = (live.k_cur > live.k_last) | (gdone if lt is None else gdone & lt.done)
            if done.any():
                fin = live.idx[done]
                out_rgba[fin, :3] = col[done]
                out_rgba[fin, 3] = acc[done]
                out_depth[:, fin] = tracker.result(done)
                if lt is not None:
                    seg_table[fin], seg_n[fin] = lt.result(torch.nonzero(done).flatten())
                    lt.select(~done)
                keep = ~done
                live = live.select(keep)
                acc, col, gdone = acc[keep], col[keep], gdone[keep]
                tracker.select(keep)
    V, H, W = (len(views), camera.height, camera.width) if pixels is None else (n, 1, 1)
    bg = torch.as_tensor(settings.background, dtype=cdtype, device=device)
    acc = out_rgba[:, 3:4]
    rgb = (out_rgba[:, :3] + (1.0 - acc) * bg).clamp(0.0, 1.0)
    rgb = rgb.to(torch.float32).reshape(V, H, W, 3).permute(0, 3, 1, 2).contiguous()
    segments = None if seg_table is None else (seg_table, seg_n)
    return rgb, acc.to(torch.float32).reshape(V, 1, H, W), out_depth, segments
