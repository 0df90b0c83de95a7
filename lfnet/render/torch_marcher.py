"""The torch marcher: ``grid_sample`` over blocks of samples for all rays at once (CPU or CUDA).

Same semantics as the compiled kernel (:mod:`lfnet.render.numba_marcher`): the fixed sample lattice
``t_k = (k + j)·Δs``, opacity-corrected TF lookup (or the pre-integrated segment table), front-to-back
compositing, every heuristic in the same pass. Rays are processed in chunks sized to a memory budget; within
a chunk, each iteration fetches ``samples_per_block`` samples of every live ray, and rays that are done
(opacity reached the termination threshold or the lattice ran out) are compacted away before the next
iteration.

One iteration is three functions joined by :class:`RaySamples` (STYLE §4):

    :func:`sample_block` (lattice → positions) → :func:`query_volume` (positions → opacity and colour per
    sample or slab) → :func:`composite_block` (front to back, early termination) + :class:`HeuristicTracker`
    (the depth heuristics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import torch
import torch.nn.functional as F

from lfnet.camera import LightFieldCamera

from .preintegration import SAME_VALUE
from .prepare import MarchInputs, jitter_offsets
from .settings import RenderSettings, Shading
from .shading import SURFACE_MIN_ALPHA, SURFACE_MIN_DV
from .torch_layers import LayerTracker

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


def _first_true(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per row: whether any entry is true and the index of the first true one."""
    any_ = mask.any(dim=1)
    idx = mask.to(torch.uint8).argmax(dim=1)  # first maximal value
    return any_, idx


# ---------------------------------------------------------------------------------------------- containers
@dataclass
class LiveRays:
    """The rays of one chunk still being marched (``m`` of them); compacted as rays finish.

    Attributes:
        idx: ``[m]`` long, each ray's index in the output (view-major ray order).
        origins, directions: ``[m, 3]`` world ``(x, y, z)``; directions unit length.
        z_per_t: ``[m]`` eye depth per unit distance along the ray.
        k_cur: ``[m]`` lattice index of the next sample to fetch.
        k_last: ``[m]`` lattice index of the ray's last sample.
        offset: ``[m]`` the ray's lattice offset ``j`` (fraction of a step; 0 without jitter).
        t_lo, t_hi: ``[m]`` the ray's range inside the box and the near (clip) / far planes, where slab ends
            are read (pre-integration).
    """

    idx: torch.Tensor
    origins: torch.Tensor
    directions: torch.Tensor
    z_per_t: torch.Tensor
    k_cur: torch.Tensor
    k_last: torch.Tensor
    offset: torch.Tensor
    t_lo: torch.Tensor
    t_hi: torch.Tensor

    def select(self, keep: torch.Tensor) -> LiveRays:
        """The rays where ``keep [m]`` is true."""
        return LiveRays(*(getattr(self, f.name)[keep] for f in fields(self)))


@dataclass
class RaySamples:
    """One block of ``S`` lattice samples on each of ``m`` rays: the sampler's output, the volume query's input.

    Attributes:
        t: ``[m, S]`` distance of each sample from the ray's origin, ``(k + j)·Δs``.
        valid: ``[m, S]`` bool, the sample lies on the ray's lattice range (``k ≤ k_last``).
        points: ``[m, P, 3]`` world positions ``(x, y, z)``: of the samples (``P = S``), or with
            pre-integration of the ends of their slabs ``[t − Δs/2, t + Δs/2]`` (``P = S + 1``: sample ``s``'s
            slab runs from ``points[:, s]`` to ``points[:, s + 1]``).
        directions: ``[m, 3]`` the rays' unit directions (for shading).
        z_per_t: ``[m]`` eye depth per unit distance (``z = t·z_per_t``).
        step: ``Δs`` in world units.
        t_lo, t_hi: ``[m]`` the range slab ends (and depths located inside slabs) are kept in.
    """

    t: torch.Tensor
    valid: torch.Tensor
    points: torch.Tensor
    directions: torch.Tensor
    z_per_t: torch.Tensor
    step: float
    t_lo: torch.Tensor
    t_hi: torch.Tensor

    @property
    def slabs(self) -> bool:
        """Whether the points include each slab's back end (pre-integration)."""
        return self.points.shape[1] == self.t.shape[1] + 1

    @property
    def z(self) -> torch.Tensor:
        """``[m, S]`` eye depth of each sample."""
        return self.t * self.z_per_t[:, None]


@dataclass
class VolumeFields:
    """What :func:`query_volume` reads, on the marching device.

    Attributes:
        volume: ``[1, 1, D, H, W]`` intensities (sampling dtype).
        gradient: ``[1, 3, D, H, W]`` world gradient ``(x, y, z)`` or ``None`` (no shading).
        lut: ``[L, 4]`` opacity-corrected RGBA table (accumulation dtype).
        preint: ``[N·N, 4]`` pre-integrated segment table, row ``i_front·N + j_back``, premultiplied colour;
            ``None`` for point sampling.
        centroid: ``[N·N, 1]`` each slab's shading point, a fraction of the slab from its front (rows as
            ``preint``); ``None`` without pre-integration or shading.
        box_min: ``[3]`` world position of voxel ``(0, 0, 0)``.
        to_norm: ``[3]`` world → ``grid_sample`` scale (``align_corners=True``).
        shading: :class:`Shading` or ``None``; light: ``[3]`` unit direction towards a fixed light or ``None``.
    """

    volume: torch.Tensor
    gradient: torch.Tensor | None
    lut: torch.Tensor
    preint: torch.Tensor | None
    centroid: torch.Tensor | None
    box_min: torch.Tensor
    to_norm: torch.Tensor
    shading: Shading | None
    light: torch.Tensor | None


@dataclass
class Composited:
    """What :func:`composite_block` returns for one block (``[m, S]`` unless noted).

    Attributes:
        weight: each sample's contribution ``T_before·α`` (0 for dropped samples).
        acc_before, acc_after: accumulated opacity before and after each sample.
        keep: bool, the sample is valid and not past early termination.
        colour: ``[m, 3]`` the block's premultiplied colour.
        acc: ``[m]`` accumulated opacity after the block.
        terminated: ``[m]`` bool, the ray reached the termination opacity in this block.
    """

    weight: torch.Tensor
    acc_before: torch.Tensor
    acc_after: torch.Tensor
    keep: torch.Tensor
    colour: torch.Tensor
    acc: torch.Tensor
    terminated: torch.Tensor


# ---------------------------------------------------------------------------------------------- the parts
def sample_block(rays: LiveRays, n: int, step: float, slabs: bool) -> RaySamples:
    """The next ``n`` lattice samples of every live ray (and, for ``slabs``, the back end of the last slab)."""
    offs = torch.arange(n + 1 if slabs else n, device=rays.k_cur.device, dtype=rays.k_cur.dtype)
    ks = rays.k_cur[:, None] + offs  # [m, P]
    t = (ks[:, :n] + rays.offset[:, None]) * step
    # slab ends at (k + j − ½)·Δs (the numba kernel rounds them the same way)
    t_pts = t
    if slabs:
        t_pts = torch.minimum(torch.maximum((ks + rays.offset[:, None] - 0.5) * step, rays.t_lo[:, None]),
                              rays.t_hi[:, None])  # fmt: skip
    points = rays.origins[:, None, :] + t_pts[..., None] * rays.directions[:, None, :]
    return RaySamples(
        t=t,
        valid=ks[:, :n] <= rays.k_last[:, None],
        points=points,
        directions=rays.directions,
        z_per_t=rays.z_per_t,
        step=step,
        t_lo=rays.t_lo,
        t_hi=rays.t_hi,
    )


def _lerp_lut(lut: torch.Tensor, val: torch.Tensor) -> torch.Tensor:
    """``lut [L, C]`` linearly interpolated at intensities ``val [...]`` → ``[..., C]``."""
    L = lut.shape[0]
    xl = val * (L - 1)
    il = xl.long().clamp(0, L - 2)
    fl = (xl - il.to(val.dtype))[..., None]
    return lut[il] * (1.0 - fl) + lut[il + 1] * fl


def _bilerp_table(table: torch.Tensor, front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
    """``table [N·N, C]`` bilinearly interpolated at ``(front, back) [...]`` → ``[..., C]``."""
    N = math.isqrt(table.shape[0])
    xf = front * (N - 1)
    i0 = xf.long().clamp(0, N - 2)
    fi = (xf - i0.to(front.dtype))[..., None]
    xb = back * (N - 1)
    j0 = xb.long().clamp(0, N - 2)
    fj = (xb - j0.to(back.dtype))[..., None]
    r0 = i0 * N + j0
    lo = table[r0] * (1.0 - fj) + table[r0 + 1] * fj
    hi = table[r0 + N] * (1.0 - fj) + table[r0 + N + 1] * fj
    return lo * (1.0 - fi) + hi * fi


def query_volume(samples: RaySamples, fields: VolumeFields, cdtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """Opacity and (not premultiplied) colour of each sample, or of each slab with pre-integration.

    A slab's colour is its pre-integrated colour divided by its opacity (its mean colour), so that shading
    and compositing treat samples and slabs alike; slabs whose end values differ by at most ``SAME_VALUE``
    use the 1-D table at their front value. Shading uses the gradient at the sample, or for a slab at the
    centroid of its absorption (:mod:`lfnet.render.shading`).

    Returns:
        ``(alpha [m, S], colour [m, S, 3])``, zero opacity for invalid samples.
    """
    m, S = samples.t.shape
    P = samples.points.shape[1]
    g = ((samples.points - fields.box_min) * fields.to_norm - 1.0).clamp(-1.0, 1.0).to(fields.volume.dtype)
    grid = g.view(1, -1, 1, 1, 3)
    val = F.grid_sample(fields.volume, grid, mode="bilinear", padding_mode="border", align_corners=True)
    val = val.view(m, P).to(cdtype)
    front = val[:, :S]
    rgba = _lerp_lut(fields.lut, front)  # [m, S, 4]
    if samples.slabs:
        back = val[:, 1:]
        seg = _bilerp_table(fields.preint, front, back)
        mean = seg[..., :3] / seg[..., 3:].clamp_min(torch.finfo(cdtype).tiny)
        seg = torch.cat([mean, seg[..., 3:]], dim=-1)
        rgba = torch.where(((back - front).abs() <= SAME_VALUE)[..., None], rgba, seg)
    a = torch.where(samples.valid, rgba[..., 3], torch.zeros_like(front))
    c = rgba[..., :3]
    if fields.shading is not None:
        gpts = g
        if samples.slabs:  # where each slab absorbs its light, on the data's crossing (lfnet.render.shading)
            u = _shading_fraction(samples, fields, front, back, rgba[..., 3], cdtype)
            pts = samples.points[:, :S] + u[..., None] * (samples.points[:, 1:] - samples.points[:, :S])
            gpts = ((pts - fields.box_min) * fields.to_norm - 1.0).clamp(-1.0, 1.0).to(fields.volume.dtype)
        gv = F.grid_sample(fields.gradient, gpts.view(1, -1, 1, 1, 3), mode="bilinear", padding_mode="border",
                           align_corners=True)  # fmt: skip
        gv = gv.view(3, m, -1).permute(1, 2, 0).to(cdtype)  # [m, S, 3]
        c = _shade(c, gv, samples.directions, fields.shading, fields.light)
    return a, c


def _shading_fraction(samples: RaySamples, fields: VolumeFields, front: torch.Tensor, back: torch.Tensor,
                      alpha: torch.Tensor, cdtype: torch.dtype) -> torch.Tensor:  # fmt: skip
    """``[m, S]`` each slab's shading point, a fraction of the slab from its front: the centroid of its absorption,
    then ``surface_steps`` regula-falsi steps onto the data's crossing for steep slabs of opacity ``alpha [m, S]``
    (as :func:`lfnet.render.shading.shading_fraction`)."""
    S = front.shape[1]
    u = _bilerp_table(fields.centroid, front, back)[..., 0]
    steps = fields.shading.surface_steps
    if steps == 0:
        return u
    steep = ((back - front).abs() > SURFACE_MIN_DV) & (alpha >= SURFACE_MIN_ALPHA)
    target = front + u * (back - front)
    ua, sa = torch.zeros_like(u), front - target
    ub, sb = torch.ones_like(u), back - target
    pf, pb = samples.points[:, :S], samples.points[:, 1:]
    for _ in range(steps):
        g = ((pf + u[..., None] * (pb - pf) - fields.box_min) * fields.to_norm - 1.0).clamp(-1.0, 1.0)
        sc = F.grid_sample(fields.volume, g.to(fields.volume.dtype).view(1, -1, 1, 1, 3), mode="bilinear",
                           padding_mode="border", align_corners=True)  # fmt: skip
        sc = sc.view_as(u).to(cdtype) - target
        left = (sc < 0.0) == (sa < 0.0)  # the crossing lies behind u: keep [u, ub]
        ua, sa = torch.where(left, u, ua), torch.where(left, sc, sa)
        ub, sb = torch.where(left, ub, u), torch.where(left, sb, sc)
        nxt = torch.where(sa != sb, ua + sa / torch.where(sa != sb, sa - sb, 1.0) * (ub - ua), 0.5 * (ua + ub))
        u = torch.where(steep, nxt, u)
    return u


def composite_block(acc: torch.Tensor, alpha: torch.Tensor, colour: torch.Tensor, valid: torch.Tensor,
                    term: float) -> Composited:  # fmt: skip
    """Front-to-back compositing of one block onto rays with accumulated opacity ``acc [m]``.

    Samples after the first one whose accumulated opacity reaches ``term`` are dropped (early termination).
    """
    one_minus = 1.0 - alpha
    trans_excl = torch.cumprod(torch.cat([torch.ones_like(alpha[:, :1]), one_minus[:, :-1]], 1), 1)
    trans_before = (1.0 - acc)[:, None] * trans_excl  # transmittance before each sample
    w = trans_before * alpha
    acc_after = 1.0 - trans_before * one_minus
    reached = (acc_after >= term) & (alpha > 0)
    before_reach = (torch.cumsum(reached.to(torch.int32), 1) - reached.to(torch.int32)) == 0
    keep = before_reach & valid
    w = torch.where(keep, w, torch.zeros_like(w))
    last_keep = torch.where(keep, acc_after, torch.zeros_like(acc_after)).amax(1)
    return Composited(
        weight=w,
        acc_before=1.0 - trans_before,
        acc_after=acc_after,
        keep=keep,
        colour=(w[..., None] * colour).sum(1),
        acc=torch.maximum(acc, last_keep),
        terminated=reached.any(1),
    )


class HeuristicTracker:
    """The depth heuristics of ``m`` rays, updated block by block (definitions: :data:`HEURISTICS`).

    Point samples report their own depth. A slab ``[t − Δs/2, t + Δs/2]`` locates an opacity crossing
    (``first_hit`` on its own opacity, ``threshold`` and ``two_layer`` on the accumulated one) inside itself
    by linear interpolation of the accumulated opacity, and stands at its midpoint ``t`` (its sample) for
    ``peak``, ``gradient`` and ``expected``.
    """

    _SLOTS = ("first_hit", "threshold", "low", "high", "peak", "gradient")

    def __init__(self, m: int, dtype: torch.dtype, device: torch.device, settings: RenderSettings, fh_alpha: float):
        self.depth = torch.full((6, m), math.inf, dtype=dtype, device=device)  # in _SLOTS order
        self.a_peak = torch.zeros(m, dtype=dtype, device=device)
        self.w_max = torch.zeros(m, dtype=dtype, device=device)
        self.sw = torch.zeros(m, dtype=dtype, device=device)
        self.swz = torch.zeros(m, dtype=dtype, device=device)
        self.levels = (settings.threshold, *settings.two_layer)
        self.fh_alpha = fh_alpha

    def update(self, samples: RaySamples, comp: Composited, alpha: torch.Tensor) -> None:
        z = samples.z
        zpt = samples.z_per_t[:, None]
        a = torch.where(comp.keep, alpha, torch.zeros_like(alpha))
        w = comp.weight
        crossed = comp.keep & (a > 0)
        if samples.slabs:  # a slab's midpoint is its sample; its front is half a step before
            frac = (self.fh_alpha / a.clamp_min(torch.finfo(a.dtype).tiny)).clamp(max=1.0)
            z_first = self._inside(samples.t + (frac - 0.5) * samples.step, samples) * zpt
        else:
            z_first = z
        for slot, cond, level in (
            (0, a > self.fh_alpha, None),
            (1, comp.acc_after >= self.levels[0], self.levels[0]),
            (2, comp.acc_after >= self.levels[1], self.levels[1]),
            (3, comp.acc_after >= self.levels[2], self.levels[2]),
        ):
            anyc, first = _first_true(crossed & cond)
            upd = anyc & torch.isinf(self.depth[slot])
            if not upd.any():
                continue
            if level is None:
                zc = z_first
            elif samples.slabs:
                frac = ((level - comp.acc_before) / w.clamp_min(torch.finfo(w.dtype).tiny)).clamp(0.0, 1.0)
                zc = self._inside(samples.t + (frac - 0.5) * samples.step, samples) * zpt
            else:
                zc = z
            self.depth[slot] = torch.where(upd, zc.gather(1, first[:, None])[:, 0], self.depth[slot])
        bmax, barg = a.max(dim=1)
        upd = bmax > self.a_peak
        self.depth[4] = torch.where(upd, z.gather(1, barg[:, None])[:, 0], self.depth[4])
        self.a_peak = torch.where(upd, bmax, self.a_peak)
        wmax_b, warg = w.max(dim=1)
        upd = wmax_b > self.w_max
        self.depth[5] = torch.where(upd, z.gather(1, warg[:, None])[:, 0], self.depth[5])
        self.w_max = torch.where(upd, wmax_b, self.w_max)
        self.sw = self.sw + w.sum(1)
        self.swz = self.swz + (w * z).sum(1)

    @staticmethod
    def _inside(t: torch.Tensor, samples: RaySamples) -> torch.Tensor:
        return torch.minimum(torch.maximum(t, samples.t_lo[:, None]), samples.t_hi[:, None])

    def result(self, rows: torch.Tensor) -> torch.Tensor:
        """``[6, len(rows)]`` eye depths in :data:`HEURISTICS` order for the rays ``rows`` (+inf: unmet)."""
        d = self.depth[:, rows]
        sw = self.sw[rows]
        two = torch.where(torch.isinf(d[3]), d[2], d[3])
        expected = torch.where(sw > 0, self.swz[rows] / sw.clamp_min(torch.finfo(sw.dtype).tiny), math.inf)
        return torch.stack([d[0], d[1], two, d[4], d[5], expected])

    def select(self, keep: torch.Tensor) -> None:
        self.depth = self.depth[:, keep]
        self.a_peak, self.w_max, self.sw, self.swz = (x[keep] for x in (self.a_peak, self.w_max, self.sw, self.swz))


# ---------------------------------------------------------------------------------------------- the marcher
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
