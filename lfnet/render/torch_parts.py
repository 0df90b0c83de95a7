"""The three parts of one torch-marcher iteration and the containers that join them (STYLE §4):

    :func:`sample_block` (lattice → positions) → :func:`query_volume` (positions → opacity and colour per
    sample or slab) → :func:`composite_block` (front to back, early termination).

:class:`LiveRays` holds the rays still marching, :class:`RaySamples` one block of their samples,
:class:`VolumeFields` what the query reads and :class:`Composited` what compositing a block gives; each part can be
tested and timed alone. The driver is :func:`lfnet.render.torch_marcher.march_torch`, the depth heuristics
:class:`lfnet.render.torch_heuristics.HeuristicTracker`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
import torch.nn.functional as F

from .preintegration import SAME_VALUE
from .settings import Shading
from .shading import SURFACE_MIN_ALPHA, SURFACE_MIN_DV

__all__ = ["Composited", "LiveRays", "RaySamples", "VolumeFields", "composite_block", "query_volume", "sample_block"]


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
