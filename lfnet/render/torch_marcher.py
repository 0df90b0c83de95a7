"""The torch marcher: ``grid_sample`` over blocks of samples for all rays at once (CPU or CUDA).

Same semantics as the compiled kernel (:mod:`lfnet.render.numba_marcher`): the fixed sample lattice
``t_k = k·Δs``, opacity-corrected TF lookup, front-to-back compositing, every heuristic in the same pass.
Rays are processed in chunks sized to a memory budget; within a chunk, each iteration fetches
``samples_per_block`` samples of every live ray, and rays that are done (opacity reached the termination
threshold or the lattice ran out) are compacted away before the next iteration.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from lfnet.camera import LightFieldCamera

from .prepare import MarchInputs
from .settings import RenderSettings

__all__ = ["march_torch"]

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


def _first_true(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per row: whether any entry is true and the index of the first true one."""
    any_ = mask.any(dim=1)
    idx = mask.to(torch.uint8).argmax(dim=1)  # first maximal value
    return any_, idx


def march_torch(
    inputs: MarchInputs,
    camera: LightFieldCamera,
    views: list[int],
    settings: RenderSettings,
    device: torch.device | str = "cpu",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """March every pixel of ``views``.

    Returns:
        ``(rgb [V, 3, H, W] float32 over the background, alpha [V, 1, H, W], eye_depth [6, N])`` on ``device``
        (eye depth float32, or float64 when ``settings.dtype`` is float64; +inf where a heuristic is unmet).
    """
    device = torch.device(device)
    sdtype = _DTYPES[settings.dtype]
    cdtype = torch.float64 if sdtype == torch.float64 else torch.float32
    rays = camera.rays(views, device=device, dtype=cdtype)
    n = len(rays)
    step = inputs.step
    vis_lo = torch.as_tensor(inputs.visible_min, dtype=cdtype, device=device)
    vis_hi = torch.as_tensor(inputs.visible_max, dtype=cdtype, device=device)
    t0, t1 = rays.t_min.clone(), rays.t_max.clone()
    for ax in range(3):
        t0, t1 = _slab(rays.origins[:, ax], rays.directions[:, ax], vis_lo[ax], vis_hi[ax], t0, t1)
    k_start = torch.ceil(t0 / step)
    k_end = torch.floor(t1 / step)
    hit = (t1 >= t0) & (k_end >= k_start)

    vol = torch.as_tensor(inputs.volume, device=device).to(sdtype)[None, None]  # [1, 1, D, H, W]
    grad = None
    if settings.shading is not None:
        grad = torch.as_tensor(inputs.gradient, device=device).to(sdtype)[None]  # [1, 3, D, H, W]
    lut = torch.as_tensor(inputs.lut, device=device).to(cdtype)  # [L, 4]
    L = lut.shape[0]
    box_min = torch.as_tensor(inputs.box_min, dtype=cdtype, device=device)
    # world → grid_sample's normalised coordinates (align_corners=True: -1 and 1 are the end voxel centres)
    to_norm = torch.as_tensor(2.0 / (inputs.box_max - inputs.box_min), dtype=cdtype, device=device)
    lo2, hi2 = settings.two_layer
    term = settings.termination
    shading = settings.shading
    light = None
    if shading is not None and shading.light is not None:
        light = torch.as_tensor(np.asarray(shading.light) / np.linalg.norm(shading.light), dtype=cdtype,
                                device=device)  # fmt: skip

    out_rgba = torch.zeros(n, 4, dtype=cdtype, device=device)
    out_depth = torch.full((6, n), math.inf, dtype=cdtype, device=device)
    S = int(settings.samples_per_block)
    bytes_per_ray = S * (8 * 4 + 4 * 16 + (24 if grad is not None else 0))
    chunk = max(1024, int(settings.memory_budget_mb * 2**20 / bytes_per_ray))
    offs = torch.arange(S, device=device, dtype=cdtype)

    live_all = torch.nonzero(hit).flatten()
    for c0 in range(0, live_all.numel(), chunk):
        idx = live_all[c0 : c0 + chunk]
        o = rays.origins[idx]
        d = rays.directions[idx]
        zpt = rays.z_per_t[idx]
        k_cur = k_start[idx]
        k_last = k_end[idx]
        m = idx.numel()
        acc = torch.zeros(m, dtype=cdtype, device=device)
        col = torch.zeros(m, 3, dtype=cdtype, device=device)
        depth = torch.full((6, m), math.inf, dtype=cdtype, device=device)  # first, thr, low, high, peak, grad
        a_peak = torch.zeros(m, dtype=cdtype, device=device)
        w_max = torch.zeros(m, dtype=cdtype, device=device)
        sw = torch.zeros(m, dtype=cdtype, device=device)
        swz = torch.zeros(m, dtype=cdtype, device=device)
        while idx.numel() > 0:
            ks = k_cur[:, None] + offs  # [m, S]
            valid = ks <= k_last[:, None]
            t = ks * step
            pos = o[:, None, :] + t[..., None] * d[:, None, :]  # [m, S, 3] world (x, y, z)
            g = ((pos - box_min) * to_norm - 1.0).clamp(-1.0, 1.0).to(sdtype)
            grid = g.view(1, -1, 1, 1, 3)
            val = F.grid_sample(vol, grid, mode="bilinear", padding_mode="border", align_corners=True)
            val = val.view(-1, S).to(cdtype)
            xl = val * (L - 1)
            il = xl.long().clamp(0, L - 2)
            fl = (xl - il.to(cdtype))[..., None]
            rgba = lut[il] * (1.0 - fl) + lut[il + 1] * fl  # [m, S, 4]
            a = torch.where(valid, rgba[..., 3], torch.zeros_like(val))
            c = rgba[..., :3]
            if shading is not None:
                gv = F.grid_sample(grad, grid, mode="bilinear", padding_mode="border", align_corners=True)
                gv = gv.view(3, -1, S).permute(1, 2, 0).to(cdtype)  # [m, S, 3]
                c = _shade(c, gv, d, shading, light)
            # front-to-back within the block: transmittance before each sample
            one_minus = 1.0 - a
            trans_excl = torch.cumprod(torch.cat([torch.ones_like(a[:, :1]), one_minus[:, :-1]], 1), 1)
            trans_before = (1.0 - acc)[:, None] * trans_excl
            w = trans_before * a
            acc_after = 1.0 - trans_before * one_minus
            # early termination: drop samples after the first one that reaches the threshold
            reached = (acc_after >= term) & (a > 0)
            before_reach = (torch.cumsum(reached.to(torch.int32), 1) - reached.to(torch.int32)) == 0
            keep = before_reach & valid
            w = torch.where(keep, w, torch.zeros_like(w))
            a = torch.where(keep, a, torch.zeros_like(a))
            z = t * zpt[:, None]
            crossed = keep & (a > 0)
            for slot, cond in (
                (0, a > inputs.first_hit_alpha),
                (1, acc_after >= settings.threshold),
                (2, acc_after >= lo2),
                (3, acc_after >= hi2),
            ):
                anyc, first = _first_true(crossed & cond)
                upd = anyc & torch.isinf(depth[slot])
                depth[slot] = torch.where(upd, z.gather(1, first[:, None])[:, 0], depth[slot])
            bmax, barg = a.max(dim=1)
            upd = bmax > a_peak
            depth[4] = torch.where(upd, z.gather(1, barg[:, None])[:, 0], depth[4])
            a_peak = torch.where(upd, bmax, a_peak)
            wmax_b, warg = w.max(dim=1)
            upd = wmax_b > w_max
            depth[5] = torch.where(upd, z.gather(1, warg[:, None])[:, 0], depth[5])
            w_max = torch.where(upd, wmax_b, w_max)
            sw = sw + w.sum(1)
            swz = swz + (w * z).sum(1)
            col = col + (w[..., None] * c).sum(1)
            # accumulated opacity after the last kept sample
            last_keep = torch.where(keep, acc_after, torch.zeros_like(acc_after)).amax(1)
            acc = torch.maximum(acc, last_keep)
            k_cur = k_cur + S
            done = (k_cur > k_last) | reached.any(1)
            if done.any():
                fin = idx[done]
                out_rgba[fin, :3] = col[done]
                out_rgba[fin, 3] = acc[done]
                out_depth[0, fin] = depth[0, done]
                out_depth[1, fin] = depth[1, done]
                out_depth[2, fin] = torch.where(torch.isinf(depth[3, done]), depth[2, done], depth[3, done])
                out_depth[3, fin] = depth[4, done]
                out_depth[4, fin] = depth[5, done]
                out_depth[5, fin] = torch.where(sw[done] > 0, swz[done] / sw[done].clamp_min(1e-300), math.inf)
                keep_rays = ~done
                idx, o, d, zpt, k_cur, k_last = (x[keep_rays] for x in (idx, o, d, zpt, k_cur, k_last))
                acc, col, a_peak, w_max, sw, swz = (x[keep_rays] for x in (acc, col, a_peak, w_max, sw, swz))
                depth = depth[:, keep_rays]
    V, H, W = len(views), camera.height, camera.width
    bg = torch.as_tensor(settings.background, dtype=cdtype, device=device)
    acc = out_rgba[:, 3:4]
    rgb = (out_rgba[:, :3] + (1.0 - acc) * bg).clamp(0.0, 1.0)
    rgb = rgb.to(torch.float32).reshape(V, H, W, 3).permute(0, 3, 1, 2).contiguous()
    return rgb, acc.to(torch.float32).reshape(V, 1, H, W), out_depth


def _shade(c, gv, d, shading, light):
    """Blinn-Phong on ``c [m, S, 3]`` with world gradient ``gv [m, S, 3]`` and ray directions ``d [m, 3]``."""
    gl = gv.norm(dim=-1, keepdim=True)
    nrm = -gv / gl.clamp_min(1e-30)
    view = -d[:, None, :].expand_as(gv)
    lv = view if light is None else light.expand_as(gv)
    h = lv + view
    hl = h.norm(dim=-1, keepdim=True)
    ndl = (nrm * lv).sum(-1, keepdim=True).abs()
    ndh = torch.where(hl > 1e-12, (nrm * h).sum(-1, keepdim=True).abs() / hl.clamp_min(1e-30), 1.0)
    shaded = (c * (shading.ambient + shading.diffuse * ndl) + shading.specular * ndh**shading.shininess).clamp(max=1.0)
    return torch.where(gl > 1e-6, shaded, c)
