"""The compiled CPU marcher: one numba-parallel loop over all rays of all requested views.

It generates each ray from the camera parameters inside the kernel (no per-ray arrays to build), clips it
to the near/far planes and to the box of visible bricks, then marches the fixed sample lattice
``t_k = (k + j)·Δs`` (see :mod:`lfnet.render.prepare`), skipping invisible bricks and stopping once the
accumulated opacity reaches the termination threshold. Every depth heuristic is tracked in the same loop.
With pre-integration each sample stands for the slab ``[t − Δs/2, t + Δs/2]``: the kernel reads the value at
the slab's back end (carried over as the next slab's front when the next sample is marched) and looks the
pair up in the segment table; a lit slab is shaded where it absorbs its light (:mod:`lfnet.render.shading`).
The torch backend (:mod:`lfnet.render.torch_marcher`) implements the same
semantics and is the reference this kernel is tested against.

The kernel stays one long loop rather than the torch backend's sampler → volume query → compositor split:
the per-ray state (accumulators, heuristic trackers, the carried slab end) lives in registers across the
loop, and the parts are marked by comments. Modes that are off are passed as ``None`` (the segment table,
the jitter offsets), so numba compiles one specialisation per mode and prunes their branches: as run-time
flags they made point sampling 10–25 % slower (measured against the kernel before pre-integration). A ray
subset, which changes only how each ray is set up and where its outputs go (once per ray, not per sample), is
a run-time flag instead: the full render and the re-cast rays share one specialisation (each one costs
20–50 s of compiling on a cold cache).

The helpers it inlines live beside it: ray/box clipping, table reads and opacity crossings in
:mod:`lfnet.render._kernels`, the depth-layer segments in :mod:`lfnet.render.numba_layers`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from lfnet.camera import LightFieldCamera

from ._kernels import bilerp_channel as _bilerp
from ._kernels import crossing as _crossing
from ._kernels import cube_exit as _cube_exit
from ._kernels import slab as _slab
from ._kernels import trilinear as _trilinear
from ._kernels import voxel as _voxel
from .numba_layers import N_LAYER_FIELDS
from .numba_layers import layer_close as _layer_close
from .numba_layers import layer_finish as _layer_finish
from .preintegration import SAME_VALUE
from .prepare import MarchInputs, jitter_offsets
from .settings import RenderSettings
from .shading import blinn_phong, gradient_at, shading_fraction

__all__ = ["TILE", "MarchOutput", "march_numba", "tile_order"]

# Output depth planes, in this order (eye depths; +inf where a heuristic is never met)
_FIRST, _THRESH, _TWO, _PEAK, _GRAD, _EXP = range(6)
_NAMES = ("first_hit", "threshold", "two_layer", "peak", "gradient", "expected")


@numba.njit(
    parallel=True, cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", boundscheck=False
)
def _march_kernel(
    origins, shifts, basis, tanx, tany, width, height, z_start, z_far,
    vis_min, vis_max, box_min, vpw,
    vol, vscale, lut, grad, gmode, gs, empty_dist, brick, use_ess, preint, cent, jit,
    step, term, fh_alpha, thr, low, high, want,
    shade, ka, kd, ks, shin, headlight, light, n_surf, bg,
    out_rgb, out_alpha, out_depth, out_samples, out_bricks,
    lay, lay_n, ltol, lterm, lmin, pix, subset,
):  # fmt: skip
    V = origins.shape[0]
    D, H, W = vol.shape
    L = lut.shape[0]
    same = SAME_VALUE
    nbz, nby, nbx = empty_dist.shape
    inv_brick = 1.0 / brick
    inv_step = 1.0 / step
    bw = np.empty(3)  # world size of a brick along x, y, z
    for a in range(3):
        bw[a] = brick / vpw[a]
    # subset (a ray subset): ray r is pixel pix[r] = view·H·W + y·W + x; its outputs go to position r of one
    # [1, ·, N] plane. Each ray is set up from its view's parameters here, as in the full render.
    n_rays = pix.shape[0] if subset else V * height * width
    for r in numba.prange(n_rays):
        q = np.int64(r)  # (prange counts unsigned: int64 keeps q, v, p integers when pix is given)
        if subset:
            q = pix[r]
        v = q // (height * width)
        p = q - v * height * width
        ov = v
        op = p
        if subset:
            ov = 0
            op = np.int64(r)
        py = p // width
        px = p - py * width
        cx = (2.0 * (px + 0.5) / width - 1.0) * tanx + shifts[v, 0]
        cy = (1.0 - 2.0 * (py + 0.5) / height) * tany + shifts[v, 1]
        dx = cx * basis[0, 0] + cy * basis[1, 0] + basis[2, 0]
        dy = cx * basis[0, 1] + cy * basis[1, 1] + basis[2, 1]
        dz = cx * basis[0, 2] + cy * basis[1, 2] + basis[2, 2]
        nrm = math.sqrt(dx * dx + dy * dy + dz * dz)
        dx /= nrm
        dy /= nrm
        dz /= nrm
        zpt = 1.0 / nrm
        idx = 1.0 / dx if abs(dx) > 1e-15 else 0.0
        idy = 1.0 / dy if abs(dy) > 1e-15 else 0.0
        idz = 1.0 / dz if abs(dz) > 1e-15 else 0.0
        ox, oy, oz = origins[v, 0], origins[v, 1], origins[v, 2]
        t0 = z_start / zpt
        t1 = z_far / zpt
        if preint is not None:  # slab ends are read inside the box and the near (clip) / far range only
            t0, t1 = _slab(ox, dx, box_min[0], box_min[0] + (W - 1) / vpw[0], t0, t1)
            t0, t1 = _slab(oy, dy, box_min[1], box_min[1] + (H - 1) / vpw[1], t0, t1)
            t0, t1 = _slab(oz, dz, box_min[2], box_min[2] + (D - 1) / vpw[2], t0, t1)
        t_lo = t0
        t_hi = t1
        t0, t1 = _slab(ox, dx, vis_min[0], vis_max[0], t0, t1)
        t0, t1 = _slab(oy, dy, vis_min[1], vis_max[1], t0, t1)
        t0, t1 = _slab(oz, dz, vis_min[2], vis_max[2], t0, t1)
        cr = 0.0
        cg = 0.0
        cb = 0.0
        acc = 0.0
        z_first = math.inf
        z_thr = math.inf
        z_low = math.inf
        z_high = math.inf
        z_peak = math.inf
        a_peak = 0.0
        z_grad = math.inf
        w_max = 0.0
        sw = 0.0
        swz = 0.0
        n_samples = 0
        n_bricks = 0  # empty-space checks: a visible brick entered, or an empty cube leapt over
        t_check = -math.inf
        jr = 0.0  # the ray's lattice offset, a fraction of a step
        if jit is not None:
            jr = jit[r]
        k_known = -(2**62)  # lattice index whose value (and gradient) the previous slab's back end left
        v_known = 0.0
        # layers (lay is not None): the open segment lives in registers, closed ones in lay[r] (see layers.py)
        acc_all = 0.0  # accumulated opacity, continued past early termination down to the transmittance floor
        gdone = False  # the colour, opacity and heuristics stopped at early termination
        n_closed = 0
        o_open = False
        o_r = 0.0
        o_g = 0.0
        o_b = 0.0
        o_a = 0.0
        o_gw = 0.0
        o_s = 0.0
        o_zn = 0.0
        o_zf = 0.0
        if t1 >= t0:
            k = int(math.ceil(t0 / step - jr))
            k_end = int(math.floor(t1 / step - jr))
            while k <= k_end:
                t = (k + jr) * step
                check = use_ess and t >= t_check
                ux = 0.0
                uy = 0.0
                uz = 0.0
                if preint is None:
                    ux, uy, uz = _voxel(ox, oy, oz, dx, dy, dz, t, box_min, vpw, W, H, D)
                elif check:  # (a slab reads its ends, not its sample: only skipping needs the sample's brick)
                    ux, uy, uz = _voxel(ox, oy, oz, dx, dy, dz, t, box_min, vpw, W, H, D)
                if check:
                    n_bricks += 1
                    bx = min(int(ux * inv_brick), nbx - 1)
                    by = min(int(uy * inv_brick), nby - 1)
                    bz = min(int(uz * inv_brick), nbz - 1)
                    lk = empty_dist[bz, by, bx]  # Chebyshev distance to the nearest visible brick
                    # where the ray leaves the cube of bricks within max(lk, 1) − 1 of this one
                    t_exit = _cube_exit(ox, oy, oz, dx, dy, dz, idx, idy, idz, bx, by, bz, max(lk, 1), bw, box_min)
                    if lk > 0:  # all of that cube is empty: leap to the first lattice sample beyond it
                        k_next = int(math.ceil(t_exit * inv_step - jr)) if t_exit < math.inf else k_end + 1
                        k = max(k + 1, k_next)
                        continue
                    t_check = t_exit  # a visible brick: no further checks until the ray leaves it
                n_samples += 1
                # ---- volume query: the sample's value, or its slab's two end values → opacity and colour
                sr = 0.0
                sg = 0.0
                sb = 0.0
                premult = False
                vx = ux
                vy = uy
                vz = uz
                if preint is not None:  # the slab [t − Δs/2, t + Δs/2]; its front is the previous slab's back
                    # slab ends at (k + j − ½)·Δs, rounded as the torch backend rounds them
                    vx, vy, vz = _voxel(
                        ox, oy, oz, dx, dy, dz, min((k + 1 + jr - 0.5) * step, t_hi), box_min, vpw, W, H, D
                    )
                    vb = _trilinear(vol, vx, vy, vz) * vscale
                    if k == k_known:
                        val = v_known
                    else:
                        fx, fy, fz = _voxel(
                            ox, oy, oz, dx, dy, dz, max((k + jr - 0.5) * step, t_lo), box_min, vpw, W, H, D
                        )
                        val = _trilinear(vol, fx, fy, fz) * vscale
                    k_known = k + 1
                    v_known = vb
                else:
                    val = _trilinear(vol, ux, uy, uz) * vscale
                    vb = val
                a = 0.0
                table = False
                if preint is not None:
                    table = abs(vb - val) > same
                    if table:  # pre-integrated slab: bilinear in the (front, back) table, colour premultiplied
                        NP = preint.shape[0]
                        xf = val * (NP - 1)
                        i0 = min(max(int(xf), 0), NP - 2)
                        fi = xf - i0
                        xb = vb * (NP - 1)
                        j0 = min(max(int(xb), 0), NP - 2)
                        fj = xb - j0
                        a = _bilerp(preint, i0, j0, fi, fj, 3)
                        if a > 0.0:
                            # shading needs the slab's mean colour C / α; unshaded, C is composited as it is
                            ia = 1.0 / a if shade else 1.0
                            premult = not shade
                            sr = ia * _bilerp(preint, i0, j0, fi, fj, 0)
                            sg = ia * _bilerp(preint, i0, j0, fi, fj, 1)
                            sb = ia * _bilerp(preint, i0, j0, fi, fj, 2)
                if not table:  # a point sample, or a slab of constant value: the 1-D table
                    xl = val * (L - 1)
                    il = min(max(int(xl), 0), L - 2)
                    fl = xl - il
                    a = lut[il, 3] * (1.0 - fl) + lut[il + 1, 3] * fl
                    if a > 0.0:
                        sr = lut[il, 0] * (1.0 - fl) + lut[il + 1, 0] * fl
                        sg = lut[il, 1] * (1.0 - fl) + lut[il + 1, 1] * fl
                        sb = lut[il, 2] * (1.0 - fl) + lut[il + 1, 2] * fl
                if a > 0.0:
                    if shade:
                        if cent is not None:  # a slab: at the centroid of its absorption (lfnet.render.shading)
                            tf_ = max((k + jr - 0.5) * step, t_lo)
                            tb_ = min((k + 1 + jr - 0.5) * step, t_hi)
                            uc = shading_fraction(cent, vol, vscale, val, vb, a, ox, oy, oz, dx, dy, dz, tf_, tb_,
                                                  n_surf, box_min, vpw, W, H, D)  # fmt: skip
                            vx, vy, vz = _voxel(ox, oy, oz, dx, dy, dz, tf_ + uc * (tb_ - tf_), box_min, vpw, W, H, D)
                        if gmode == 0:  # the stored gradient volume
                            gx = _trilinear(grad[0], vx, vy, vz)
                            gy = _trilinear(grad[1], vx, vy, vz)
                            gz = _trilinear(grad[2], vx, vy, vz)
                        else:  # computed here from the voxels around the point (1: central, 2: Sobel)
                            gx, gy, gz = gradient_at(vol, vx, vy, vz, gmode == 2, gs)
                        sr, sg, sb = blinn_phong(sr, sg, sb, gx, gy, gz, dx, dy, dz, headlight, light, ka, kd, ks, shin)
                    z = t * zpt
                    if not gdone:
                        # ---- compositor: front to back
                        w = (1.0 - acc) * a
                        acc_before = acc
                        cw = w  # weight of the colour: the mean colour's, or (unshaded slabs) the premultiplied's
                        if preint is not None:
                            if premult:
                                cw = 1.0 - acc
                        cr += cw * sr
                        cg += cw * sg
                        cb += cw * sb
                        acc += w
                        # ---- heuristics: point samples report their own depth; a slab locates a crossing inside
                        # itself by linear interpolation of the accumulated opacity, and otherwise stands at its
                        # midpoint (its sample)
                        if want:  # the requested heuristics: a few comparisons per sample
                            zm = z  # a slab's midpoint is its sample
                            if preint is None:
                                if want & 1 and z_first == math.inf and a > fh_alpha:
                                    z_first = z
                                if want & 2 and z_thr == math.inf and acc >= thr:
                                    z_thr = z
                                if want & 4:
                                    if z_low == math.inf and acc >= low:
                                        z_low = z
                                    if z_high == math.inf and acc >= high:
                                        z_high = z
                            else:
                                if want & 1 and z_first == math.inf and a > fh_alpha:
                                    z_first = min(max(t + step * (fh_alpha / a - 0.5), t_lo), t_hi) * zpt
                                if want & 2 and z_thr == math.inf and acc >= thr:
                                    z_thr = _crossing(t, step, zpt, thr, acc_before, w, t_lo, t_hi)
                                if want & 4:
                                    if z_low == math.inf and acc >= low:
                                        z_low = _crossing(t, step, zpt, low, acc_before, w, t_lo, t_hi)
                                    if z_high == math.inf and acc >= high:
                                        z_high = _crossing(t, step, zpt, high, acc_before, w, t_lo, t_hi)
                            if want & 8 and a > a_peak:
                                a_peak = a
                                z_peak = zm
                            if want & 16 and w > w_max:
                                w_max = w
                                z_grad = zm
                            if want & 32:
                                sw += w
                                swz += w * zm
                    if lay is not None:  # ---- layers: this sample's share of its depth segment
                        lw_vis = (1.0 - acc_all) * a
                        acc_all += lw_vis
                        invz = 1.0 / z
                        if o_open and abs(1.0 / o_zn - invz) > ltol:  # past the segment's disparity span: close it
                            n_closed = _layer_close(lay[r], n_closed, o_r, o_g, o_b, o_a, o_gw, o_s, o_zn, o_zf)
                            o_open = False
                        if not o_open:
                            o_open = True
                            o_r = 0.0
                            o_g = 0.0
                            o_b = 0.0
                            o_a = 0.0
                            o_gw = 0.0
                            o_s = 0.0
                            o_zn = z
                        lcw = (1.0 - o_a) * a  # local (unoccluded) weights
                        ccw = lcw
                        if preint is not None:
                            if premult:
                                ccw = 1.0 - o_a
                        o_r += ccw * sr
                        o_g += ccw * sg
                        o_b += ccw * sb
                        o_a += lcw
                        o_gw += lw_vis
                        o_s += lcw * invz
                        o_zf = z
                if not gdone and acc >= term:
                    gdone = True
                if gdone and (lay is None or acc_all >= lterm):
                    break
                k += 1
        # composite over the background, written straight into the [V, 3, H·W] image layout
        rest = 1.0 - acc
        out_rgb[ov, 0, op] = min(max(cr + rest * bg[0], 0.0), 1.0)
        out_rgb[ov, 1, op] = min(max(cg + rest * bg[1], 0.0), 1.0)
        out_rgb[ov, 2, op] = min(max(cb + rest * bg[2], 0.0), 1.0)
        out_alpha[ov, op] = acc
        if want:
            out_depth[r, _FIRST] = z_first
            out_depth[r, _THRESH] = z_thr
            out_depth[r, _TWO] = z_high if z_high < math.inf else z_low
            out_depth[r, _PEAK] = z_peak
            out_depth[r, _GRAD] = z_grad
            out_depth[r, _EXP] = swz / sw if sw > 0.0 else math.inf
        out_samples[r] = n_samples
        out_bricks[r] = n_bricks
        if lay is not None:
            if o_open:
                n_closed = _layer_close(lay[r], n_closed, o_r, o_g, o_b, o_a, o_gw, o_s, o_zn, o_zf)
            lay_n[r] = _layer_finish(lay[r], n_closed, lmin)


def view_shifts(camera: LightFieldCamera, views: list[int]) -> np.ndarray:
    """Per-view image-plane window shift (sheared views), ``[V, 2]`` in units of depth-1 image coordinates."""
    off = np.asarray([camera.view_offset(v) for v in views], dtype=np.float64)
    if camera.convergence is None:
        return np.zeros((len(views), 2))
    return np.stack([-off[:, 0], off[:, 1]], axis=1) * camera.baseline / camera.convergence


class MarchOutput(NamedTuple):
    """What :func:`march_numba` returns (numpy arrays; ``N`` rays).

    Attributes:
        rgb: ``[V, 3, H, W]`` float32 over the background (a ray subset: ``[N, 3, 1, 1]``).
        alpha: ``[V, 1, H, W]`` (a subset: ``[N, 1, 1, 1]``).
        eye_depth: ``[6, N]`` float64 (a transposed view; +inf where a heuristic is unmet or not requested),
            ``None`` when no heuristic is requested.
        samples: ``[N]`` int32 volume samples (slabs) evaluated per ray.
        segments: ``(segments [N, K + 1, 8] float32, count [N] int8)`` with ``layers``, else ``None``.
        bricks: ``[N]`` int32 empty-space checks per ray (a visible brick entered or an empty cube leapt over).
    """

    rgb: np.ndarray
    alpha: np.ndarray
    eye_depth: np.ndarray | None
    samples: np.ndarray
    segments: tuple[np.ndarray, np.ndarray] | None
    bricks: np.ndarray


#: the ``pix`` of a full render (the kernel's ``subset`` flag is off): an array, so that the full render and a ray
#: subset are one specialisation of the kernel
_NO_PIXELS = np.empty(0, np.int64)

#: edge of the screen tiles a ray subset is marched in (``march_numba(tile=...)``; 0: the given order, which
#: ``select_pixels`` makes view-major and row-major: measured as fast as 4, 8 or 16 px tiles, docs/benchmarks.md)
TILE = 0


def tile_order(pixels: np.ndarray, height: int, width: int, tile: int) -> np.ndarray:
    """The permutation that groups flat pixel indices ``view·H·W + y·W + x`` by view, then by ``tile × tile``
    screen tile (row-major), then row-major inside the tile; stable, so equal keys keep their order."""
    q = np.asarray(pixels, dtype=np.int64)
    v, p = np.divmod(q, height * width)
    y, x = np.divmod(p, width)
    tiles_x = -(-width // tile)
    key = (v * (-(-height // tile)) + y // tile) * tiles_x + x // tile
    key = (key * tile + y % tile) * tile + x % tile
    return np.argsort(key, kind="stable")


def march_numba(
    inputs: MarchInputs,
    camera: LightFieldCamera,
    views: list[int],
    settings: RenderSettings,
    heuristics=_NAMES,
    pixels: np.ndarray | None = None,
    layers: tuple[int, float, float, float] | None = None,
    tile: int = TILE,
) -> MarchOutput:
    """March every pixel of ``views`` (or only ``pixels``), tracking only the requested ``heuristics`` (others
    stay +inf) and, with ``layers = (K, inverse-depth tolerance, stop opacity, min alpha)``, the depth layers
    (:mod:`lfnet.render.layers`).

    ``pixels``: flat indices ``k·H·W + y·W + x`` into ``views`` (``k`` the position in ``views``). The kernel sets
    each such ray up from its view's parameters exactly as in the full render (same direction, lattice, jitter
    offset and early termination: equal to float rounding), in the given order (``tile=0``, the default) or grouped
    by view and by ``tile × tile`` screen tile; the outputs are in the order of ``pixels``. Views are marched in
    groups within ``settings.memory_budget_mb``.
    """
    H, W = camera.height, camera.width
    origins = np.stack([camera.view_position(v) for v in views]).astype(np.float64)
    shifts = view_shifts(camera, views)
    jit = jitter_offsets(settings.jitter_seed, views, H * W) if settings.jitter else None
    pix = perm = None
    if pixels is not None:
        pix = np.asarray(pixels, dtype=np.int64).reshape(-1)
        if tile and pix.size > 1:
            perm = tile_order(pix, H, W, int(tile))
            pix = pix[perm]
        jit = None if jit is None else jit[pix]
    n = len(views) * H * W if pix is None else pix.size
    basis = np.stack([camera.right, camera.true_up, camera.forward]).astype(np.float64)
    z_start = camera.near if camera.clip_depth is None else max(camera.near, camera.clip_depth)
    shading = settings.shading
    # the gradient: a stored volume (gmode 0) or computed at each lit sample (1: central, 2: Sobel; compact volumes)
    on_sample = inputs.gradient_at_sample if shading is not None else None
    gmode = 0 if on_sample is None else (2 if on_sample == "sobel" else 1)
    grad = inputs.gradient if shading is not None and gmode == 0 else np.zeros((3, 2, 2, 2), np.float32)
    gs = float(inputs.scale) / np.asarray(inputs.voxel_world[::-1], dtype=np.float64)  # per level and voxel, x y z
    light = np.zeros(3)
    headlight = True
    if shading is not None and shading.light is not None:
        light = np.asarray(shading.light, dtype=np.float64)
        light = light / np.linalg.norm(light)
        headlight = False
    V = len(views)
    want = sum(1 << _NAMES.index(h) for h in set(heuristics))
    planes, per_plane = (V, H * W) if pix is None else (1, n)  # a subset writes one [1, ·, N] plane
    out_rgb = np.empty((planes, 3, per_plane), np.float32)
    out_alpha = np.empty((planes, per_plane), np.float32)
    out_depth = np.full((n if want else 1, 6), np.inf)  # [ray, heuristic]; only written when asked for
    out_samples = np.empty(n, np.int32)
    out_bricks = np.empty(n, np.int32)
    seg = seg_n = None
    ltol = lterm = lmin = 0.0
    if layers is not None:
        K, ltol, lterm, lmin = layers
        seg = np.zeros((n, int(K) + 1, N_LAYER_FIELDS), np.float32)  # one spare slot for the merge
        seg_n = np.zeros(n, np.int8)
    # views in groups whose per-ray outputs and scratch stay within the memory budget
    per_view = H * W * (4 * 4 + 4 + (6 * 8 if want else 0) + (0 if seg is None else seg[0].nbytes + 1))
    group = max(1, int(settings.memory_budget_mb * 2**20 // per_view))
    lo, hi = settings.two_layer
    sh = shading or type("S", (), {"ambient": 0.0, "diffuse": 0.0, "specular": 0.0, "shininess": 1.0})
    # None (not a dummy array) for the modes that are off: numba compiles a specialisation per argument
    # type and prunes the branches on ``is None``, so point sampling pays nothing for the slab or jitter code (a
    # ray subset is a flag, ``subset``: it changes each ray's set-up only)
    preint = inputs.preint
    cent = inputs.centroid if shading is not None else None
    if pix is None:  # (view slice, ray slice) of each group
        groups = [(slice(g0, min(V, g0 + group)), slice(g0 * H * W, min(V, g0 + group) * H * W))
                  for g0 in range(0, V, group)]  # fmt: skip
    else:  # a subset: its outputs are per ray, one call
        groups = [(slice(0, V), slice(0, n))]
    old = numba.get_parallel_chunksize()
    # rays differ in cost: hand them out in small chunks (a subset: about one screen tile's rays)
    numba.set_parallel_chunksize(64 if pix is not None else max(64, W))
    try:
        for gv, gr in groups:
            _march_kernel(
                origins[gv], shifts[gv], basis, camera.tan_half_fov_x, camera.tan_half_fov_y, W, H,
                float(z_start), float(camera.far),
                inputs.visible_min.astype(np.float64), inputs.visible_max.astype(np.float64),
                inputs.box_min.astype(np.float64), inputs.voxel_per_world.astype(np.float64),
                inputs.volume, float(inputs.scale), inputs.lut, grad, gmode, gs, inputs.empty_distance,
                int(inputs.brick),
                bool(settings.empty_space_skipping), preint, cent, None if jit is None else jit[gr],
                float(inputs.step), float(settings.termination), float(inputs.first_hit_alpha),
                float(settings.threshold), float(lo), float(hi), want,
                shading is not None, float(sh.ambient), float(sh.diffuse), float(sh.specular),
                float(sh.shininess), headlight, light, int(getattr(sh, "surface_steps", 0)),
                np.asarray(settings.background, dtype=np.float64),
                out_rgb[gv] if pix is None else out_rgb, out_alpha[gv] if pix is None else out_alpha,
                out_depth[gr] if want else out_depth, out_samples[gr], out_bricks[gr],
                None if seg is None else seg[gr], None if seg is None else seg_n[gr],
                float(ltol), float(lterm), float(lmin), _NO_PIXELS if pix is None else pix[gr], pix is not None,
            )  # fmt: skip
    finally:
        numba.set_parallel_chunksize(old)
    depth = out_depth if want else None
    segments = None if seg is None else (seg, seg_n)
    if pix is None:
        return MarchOutput(out_rgb.reshape(V, 3, H, W), out_alpha.reshape(V, 1, H, W),
                           None if depth is None else depth.T, out_samples, segments, out_bricks)  # fmt: skip
    rgb, alpha = out_rgb[0].T.reshape(n, 3, 1, 1), out_alpha.reshape(n, 1, 1, 1)
    if perm is not None:  # back to the order of ``pixels``
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        rgb, alpha, out_samples, out_bricks = rgb[inv], alpha[inv], out_samples[inv], out_bricks[inv]
        depth = None if depth is None else depth[inv]
        segments = None if segments is None else (seg[inv], seg_n[inv])
    return MarchOutput(np.ascontiguousarray(rgb), alpha, None if depth is None else depth.T, out_samples, segments,
                       out_bricks)  # fmt: skip
