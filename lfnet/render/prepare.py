"""What every marcher backend needs before marching: the volume's box, the opacity-corrected TF table (and
the pre-integrated segment table), the occupancy grid for empty-space skipping, (for shading) the gradient
volume and (for jitter) the per-ray lattice offsets.

Sampling convention (identical in every backend, so their images agree):
    sample ``k`` of a ray sits at distance ``t_k = (k + j)·Δs`` from the ray's origin (the view's eye), for
    every integer ``k`` with ``t_entry ≤ t_k ≤ t_exit``; ``j = 0`` unless ``jitter`` is on, then ``j ∈ [0, 1)``
    is the ray's offset (:func:`jitter_offsets`). Samples sit on this fixed lattice — not relative to the
    entry point — so tightening the entry (clipping, empty-space skipping) never moves a sample.
    Sample ``k`` stands for the slab ``[t_k − Δs/2, t_k + Δs/2]``: plain sampling charges it the TF at
    ``t_k`` (opacity corrected for ``Δs``, i.e. the midpoint rule); pre-integration integrates the TF along it,
    with the scalar linear between the values at its two ends. The ends are read inside the ray's range in
    the box and between the near (or clip) and far planes, so nothing in front of a clipping plane leaks into
    the first slab. Either way a ray takes the same slabs, each of opacity length ``Δs``.

Empty-space skipping: a brick is empty when no slab whose *sample* (midpoint) lies in it can have opacity.
For plain sampling that is the TF over the intensities its samples can interpolate; with pre-integration a
slab's ends reach up to ``Δs/2`` further, so the brick's intensity range is taken over its footprint grown
by ``ceil(Δs/2)`` voxels along each axis, and the brick is visible when the segment table has a non-zero
entry for any pair of values in that range (:func:`~lfnet.render.preintegration.square_has_opacity`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from lfnet.io.memory import proc_kib_field
from lfnet.transfer import TransferFunction, correct_opacity
from lfnet.volume import Volume

from .preintegration import preintegration_centroid, preintegration_table, square_has_opacity
from .settings import RenderSettings
from .shading import gradient_volume
from .volume_kernels import level_brick_ranges

__all__ = ["MarchInputs", "brick_ranges", "jitter_offsets", "occupancy_grid", "prepare", "prepare_record"]


@dataclass
class MarchInputs:
    """Arrays shared by the backends (numpy, float32 unless noted).

    Attributes:
        volume: ``[D, H, W]`` intensities.
        box_min: world position ``(x, y, z)`` of voxel ``(0, 0, 0)``.
        box_max: world position of the last voxel.
        voxel_per_world: voxels per world unit along ``(x, y, z)``.
        shape_xyz: ``(W, H, D)``.
        lut: ``[L, 4]`` RGBA with alpha already corrected for the step.
        step: Δs in world units.
        unit: the TF's opacity unit distance in world units.
        occupancy: ``[nbz, nby, nbx]`` uint8, 1 where a brick can be non-transparent.
        empty_distance: ``[nbz, nby, nbx]`` uint8 Chebyshev distance (in bricks) to the nearest visible brick
            (0 for visible bricks, 255 when there are none): every brick within ``k − 1`` of a brick at
            distance ``k`` is empty too, so a ray may leap across that whole cube at once.
        brick: brick edge in voxels.
        visible_min, visible_max: world AABB of the visible bricks (empty: min > max).
        first_hit_alpha: the corrected-opacity threshold equivalent to ``first_hit_eps`` on TF opacity.
        gradient: ``[3, D, H, W]`` intensity gradient (world units, components x, y, z), or ``None``: unlit, or lit
            with the gradient computed at each sample (``gradient_at_sample``).
        preint: ``[N, N, 4]`` pre-integrated segment table (``[front, back] → premultiplied RGB, α``) for
            this step, or ``None`` for plain sampling.
        centroid: ``[N, N]`` where inside a slab its light is absorbed (the shading point,
            :func:`~lfnet.render.preintegration.preintegration_centroid`), with pre-integration and shading; else
            ``None``.
        scale: the intensity of one unit of ``volume`` (a compact volume's uint16 levels; 1 for float32).
        gradient_at_sample: the estimator (``"central"``/``"sobel"``) the numba marcher evaluates at each lit sample
            from the scalar voxels instead of reading ``gradient`` (compact volumes: no gradient volume is stored);
            ``None``: read ``gradient``.
        voxel_world: voxel size along ``(z, y, x)`` in world units.
    """

    volume: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    voxel_per_world: np.ndarray
    shape_xyz: tuple[int, int, int]
    lut: np.ndarray
    step: float
    unit: float
    occupancy: np.ndarray
    empty_distance: np.ndarray
    brick: int
    visible_min: np.ndarray
    visible_max: np.ndarray
    first_hit_alpha: float
    gradient: np.ndarray | None
    preint: np.ndarray | None = None
    centroid: np.ndarray | None = None
    scale: float = 1.0
    gradient_at_sample: str | None = None
    voxel_world: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def dense_gradient(self) -> np.ndarray:
        """``gradient``, or (computed once, 12 bytes a voxel) the gradient volume of the estimator evaluated at the
        sample: for the torch marcher, which reads a gradient volume."""
        if self.gradient is None:
            data = torch.from_numpy(self.volume.astype(np.float32) * np.float32(self.scale))
            self.gradient = gradient_volume(data, self.voxel_world, self.gradient_at_sample or "sobel")
        return self.gradient


def default_step(volume: Volume) -> float:
    """Half a voxel along the longest axis, in world units (of the level held, for an OME-Zarr pyramid)."""
    return 0.5 * volume.sample_unit


def brick_ranges(data: torch.Tensor, brick: int, reach: tuple[int, int, int] = (0, 0, 0)):
    """Per-brick min and max intensity over the voxels its samples (and slabs) can interpolate from.

    Brick ``b`` along an axis holds voxel coordinates ``[b·brick, (b+1)·brick)``; a trilinear sample there
    reads voxels ``b·brick … (b+1)·brick`` inclusive, so neighbouring bricks share one voxel plane. ``reach``
    grows that footprint by whole voxels on both sides (a pre-integrated slab ends up to ``Δs/2`` from its
    sample); the volume is edge-replicated outside, as positions are clamped to the box.

    Args:
        data: ``[D, H, W]``.
        reach: voxels added on each side along ``(z, y, x)``.

    Returns:
        ``(lo, hi)``, each ``[ceil((D−1)/brick), ceil((H−1)/brick), ceil((W−1)/brick)]``.
    """
    D, H, W = data.shape
    nb = [max(1, -(-(n - 1) // brick)) for n in (D, H, W)]
    pad = [nb[i] * brick + 1 + reach[i] - n for i, n in enumerate((D, H, W))]
    x = data[None, None].float()
    # F.pad orders pads from the last axis: (W_lo, W_hi, H_lo, H_hi, D_lo, D_hi)
    x = F.pad(x, (reach[2], pad[2], reach[1], pad[1], reach[0], pad[0]), mode="replicate")
    kernel = tuple(brick + 1 + 2 * r for r in reach)
    hi = F.max_pool3d(x, kernel_size=kernel, stride=brick)[0, 0]
    lo = -F.max_pool3d(-x, kernel_size=kernel, stride=brick)[0, 0]
    return lo, hi


def occupancy_grid(lo: np.ndarray, hi: np.ndarray, alpha_lut: np.ndarray) -> np.ndarray:
    """1 where some intensity in a brick's range has non-zero opacity under the (sampled) TF.

    The lookup interpolates between table entries ``floor(v·(L−1))`` and the next, so a brick is visible when
    any entry from ``floor(lo·(L−1))`` to ``floor(hi·(L−1)) + 1`` is non-zero (conservative by construction).
    """
    L = alpha_lut.shape[0]
    nonzero = alpha_lut > 0
    # next_nz[i] = smallest j >= i with a non-zero entry (L if none)
    idx = np.where(nonzero, np.arange(L), L)
    next_nz = np.minimum.accumulate(idx[::-1])[::-1]
    i0 = np.clip(np.floor(lo * (L - 1)).astype(np.int64), 0, L - 1)
    i1 = np.clip(np.floor(hi * (L - 1)).astype(np.int64) + 1, 0, L - 1)
    return (next_nz[i0] <= i1).astype(np.uint8)


def empty_distance(occupancy: np.ndarray, cap: int = 255) -> np.ndarray:
    """Chebyshev distance (in bricks) from every brick to the nearest visible one, by repeated 3×3×3 dilation.

    >>> empty_distance(np.array([[[1, 0, 0, 0]]], np.uint8)).tolist()
    [[[0, 1, 2, 3]]]
    """
    occ = torch.as_tensor(occupancy > 0)
    dist = torch.full(occ.shape, cap, dtype=torch.uint8)
    if not occ.any():
        return dist.numpy()
    reached = occ.clone()
    dist[reached] = 0
    k = 0
    while not reached.all() and k < cap - 1:
        k += 1
        grown = F.max_pool3d(reached[None, None].float(), 3, stride=1, padding=1)[0, 0] > 0
        dist[grown & ~reached] = k
        reached = grown
    return dist.numpy()


def jitter_offsets(seed: int, views: list[int], n_pixels: int) -> np.ndarray:
    """Per-ray lattice offsets in ``[0, 1)`` (fractions of a step), ``[len(views)·n_pixels]`` float64 in ray order.

    Drawn on the host from ``(seed, view index)``, so a view gets the same offsets whichever other views are
    rendered with it, and every backend marches the same lattice.

    >>> a = jitter_offsets(3, [0, 5], 4); b = jitter_offsets(3, [5], 4)
    >>> bool(np.array_equal(a[4:], b)) and bool((a >= 0).all() and (a < 1).all())
    True
    """
    out = np.empty(len(views) * n_pixels)
    for i, v in enumerate(views):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(v), 0x117]))
        out[i * n_pixels : (i + 1) * n_pixels] = rng.random(n_pixels)
    return out


def _cached(volume: Volume, key, make):
    """Per-volume cache: brick ranges and gradients depend on the volume only, not on the TF or camera."""
    cache = volume.__dict__.setdefault("_render_cache", {})
    if key not in cache:
        cache[key] = make()
    return cache[key]


_PREPARED_KEEP = 8  # (TF, settings) combinations kept per volume


def prepare(volume: Volume, tf: TransferFunction, settings: RenderSettings) -> MarchInputs:
    """The shared marching inputs for one volume, TF and settings, cached on the volume.

    Interactive use re-renders the same scene from new cameras: the TF table, occupancy grid and its distance
    field are built once per (TF, settings) instead of per frame. TFs are immutable, so identity is a safe key
    (the cache holds the TF, so its id cannot be reused while cached).
    """
    fields = ("step", "lut_size", "empty_space_skipping", "brick_size", "first_hit_eps", "shading", "preintegrated",
              "preintegration_size")  # fmt: skip
    key = ("prepared", id(tf), *(getattr(settings, f) for f in fields))
    cache = volume.__dict__.setdefault("_render_cache", {})
    if key in cache:
        cache[key] = cache.pop(key)  # most recently used last
        return cache[key][1]
    inputs = _prepare(volume, tf, settings)
    cache[key] = (tf, inputs)
    prepared = [k for k in cache if isinstance(k, tuple) and k[0] == "prepared"]
    for old in prepared[:-_PREPARED_KEEP]:
        del cache[old]
    return inputs


def _stage(volume: Volume, name: str, t0: float) -> float:
    """Record a preparation stage's wall time on the volume (:func:`prepare_record`); returns the time now."""
    now = time.perf_counter()
    stages = volume.__dict__.setdefault("_prepare_ms", {})
    stages[name] = stages.get(name, 0.0) + 1e3 * (now - t0)
    return now


def prepare_record(volume: Volume) -> dict:
    """``timings.json["prepare"]`` (DESIGN §7): the preparation's stages in ms — reading and mapping the file into
    its store (``load``, from :func:`lfnet.volume.load_volume`), the brick ranges, the TF tables and occupancy, the
    shading tables (with a float32 volume's gradient volume; a compact volume computes it at the sample) — how the
    voxels are held, and ``peak_bytes``: the
    process's peak resident memory so far (``None`` where it cannot be read). An OME-Zarr pyramid adds (DESIGN §8)
    ``level``, ``region`` (``[[z0, z1], [y0, y1], [x0, x1]]`` voxels of that level), ``bytes_read`` (decoded bytes
    read from the store) and ``cache_hits`` (chunks served from the cache of decoded chunks), and ``levels``."""
    pyramid = volume.meta.get("pyramid")
    extra = {} if not pyramid else {k: pyramid[k] for k in ("level", "region", "bytes_read", "cache_hits", "levels")}
    return {**_stages(volume), "peak_bytes": peak_rss(), **extra}


def peak_rss() -> int | None:
    """This process's peak resident memory in bytes: ``VmHWM`` (Linux; ``ru_maxrss`` would also count the peak of a
    parent that forked it, carried over ``exec``), else ``ru_maxrss``, else ``None``."""
    hwm = proc_kib_field("/proc/self/status", "VmHWM")
    if hwm is not None:
        return hwm
    try:
        import resource

        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024  # (kB on Linux)
    except (ImportError, OSError):
        return None


def _stages(volume: Volume) -> dict:
    load = volume.meta.get("load_ms")
    stages = {**({"load": load} if load is not None else {}), **volume.__dict__.get("_prepare_ms", {})}
    held = "uint16 levels" if volume.compact else "float32"
    bytes_ = volume.store.nbytes if volume.compact else int(np.prod(volume.shape)) * 4
    return {"stages_ms": stages, "voxels": held, "voxel_bytes": bytes_}


def _prepare(volume: Volume, tf: TransferFunction, settings: RenderSettings) -> MarchInputs:
    t0 = time.perf_counter()
    store = volume.store  # a compact volume: its uint16 levels are marched as they are (lfnet.io.store)
    data = None if store is not None else volume.data.detach().to("cpu", torch.float32).contiguous()
    D, H, W = volume.shape
    ez, ey, ex = volume.extent
    cz, cy, cx = volume.centre  # (the origin, but for a region of an OME-Zarr pyramid: lfnet.io.lod)
    box_min = np.array([cx - ex / 2, cy - ey / 2, cz - ez / 2])
    box_max = np.array([cx + ex / 2, cy + ey / 2, cz + ez / 2])
    voxel_per_world = np.array([(W - 1) / ex, (H - 1) / ey, (D - 1) / ez])
    step = float(settings.step) if settings.step is not None else default_step(volume)
    unit = volume.unit_distance
    lut = tf.lut(settings.lut_size).astype(np.float64)
    lut[:, 3] = correct_opacity(lut[:, 3], step, unit)
    lut = lut.astype(np.float32)
    t0 = _stage(volume, "copy", t0)

    preint = None
    reach = (0, 0, 0)
    if settings.preintegrated:
        preint = preintegration_table(tf, step / unit, settings.preintegration_size)
        # a slab's ends lie within Δs/2 of its sample: whole voxels along (z, y, x)
        reach = tuple(int(math.ceil(0.5 * step * vpw - 1e-9)) for vpw in voxel_per_world[::-1])
    if store is not None:
        lo, hi = _cached(volume, ("bricks", settings.brick_size, reach),
                         lambda: level_brick_ranges(store.q, store.scale, settings.brick_size, reach))  # fmt: skip
    else:
        lo, hi = _cached(
            volume,
            ("bricks", settings.brick_size, reach),
            lambda: tuple(t.numpy() for t in brick_ranges(data, settings.brick_size, reach)),
        )
    t0 = _stage(volume, "brick_ranges", t0)
    occ = occupancy_grid(lo, hi, lut[:, 3])
    if preint is not None:  # exactly equal end values use the 1-D table, all others the 2-D one
        occ |= square_has_opacity(preint[..., 3], lo, hi).astype(np.uint8)
    if not settings.empty_space_skipping:
        occ = np.ones_like(occ)
    b = settings.brick_size
    nz = np.argwhere(occ > 0)  # (bz, by, bx)
    if len(nz):
        vmin_vox = nz.min(axis=0)[::-1] * b  # (x, y, z) voxel coordinates
        vmax_vox = np.minimum((nz.max(axis=0)[::-1] + 1) * b, np.array([W - 1, H - 1, D - 1]))
        visible_min = box_min + vmin_vox / voxel_per_world
        visible_max = box_min + vmax_vox / voxel_per_world
    else:
        visible_min, visible_max = np.ones(3), -np.ones(3)
    fh = settings.first_hit_eps
    first_hit_alpha = float(correct_opacity(np.array(fh), step, unit)) if fh > 0 else 0.0
    gradient = None
    centroid = None
    t0 = _stage(volume, "tables_occupancy", t0)
    on_sample = None
    if settings.shading is not None:
        kind = settings.shading.gradient
        if store is not None:  # computed at each lit sample from the levels: nothing stored, nothing to wait for
            on_sample = kind
        else:
            gradient = _cached(volume, ("gradient", kind),
                               lambda: gradient_volume(data, volume.voxel_size_world, kind))  # fmt: skip
        if preint is not None:
            centroid = preintegration_centroid(tf, step / unit, settings.preintegration_size)
    _stage(volume, "shading_tables", t0)  # (a float32 volume: its gradient volume too)
    return MarchInputs(
        volume=store.q if store is not None else data.numpy(),
        box_min=box_min,
        box_max=box_max,
        voxel_per_world=voxel_per_world,
        shape_xyz=(W, H, D),
        lut=lut,
        step=step,
        unit=unit,
        occupancy=occ,
        empty_distance=empty_distance(occ),
        brick=b,
        visible_min=visible_min,
        visible_max=visible_max,
        first_hit_alpha=first_hit_alpha,
        gradient=gradient,
        preint=preint,
        centroid=centroid,
        scale=1.0 if store is None else float(store.scale),
        gradient_at_sample=on_sample,
        voxel_world=tuple(float(v) for v in volume.voxel_size_world),
    )
