"""Batched volume ray marching: all requested views' rays in one pass, with the depth heuristics.

``render(volume, tf, camera, views=..., step=..., heuristics=...)`` is the public entry point. Two backends
share one set of semantics (:mod:`lfnet.render.prepare`): a compiled numba kernel for the CPU (the fast
path) and a torch ``grid_sample`` marcher for CUDA, which is also the reference the kernel is tested against.

The package is callable: ``lfnet.render(volume, tf, camera, ...)`` is :func:`render` (the top-level API of DESIGN §7
names the function ``lfnet.render``, which is also this package's name; a module attribute could not hold both,
since importing the subpackage rebinds it).
"""

from __future__ import annotations

import inspect
import sys
import time
import types
from dataclasses import dataclass, field

import numpy as np
import torch

from lfnet.camera import LightFieldCamera
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

from .budget import check_marching
from .layers import Layers, LayerSettings, inverse_depth_tolerance
from .prepare import MarchInputs, default_step, prepare
from .settings import HEURISTICS, RenderSettings, Shading

__all__ = [
    "HEURISTICS",
    "LayerSettings",
    "Layers",
    "RayResult",
    "RenderResult",
    "RenderSettings",
    "Shading",
    "check_scene",
    "default_step",
    "prepare",
    "render",
    "render_rays",
]

_BACKENDS = ("auto", "numba", "torch")


@dataclass
class RenderResult:
    """What :func:`render` returns (tensors on the render device, float32).

    Attributes:
        rgb: ``[V, 3, H, W]`` colour composited over the background.
        alpha: ``[V, 1, H, W]`` accumulated opacity.
        depth: heuristic name → Z-buffer ``[V, 1, H, W]`` in [0, 1] (1.0 where the heuristic is unmet).
        eye_depth: heuristic name → linear eye depth ``[V, 1, H, W]`` (``far`` where unmet), float64 precision
            kept in a float32 tensor; present when ``return_eye_depth=True``.
        views: the rendered view indices (order of the first axis).
        timings: ``{"prepare": ms, "march": ms}``.
        samples: mean number of volume samples evaluated per ray (numba backend; ``None`` for torch).
        layers: the depth layers (:class:`lfnet.render.layers.Layers`) when ``layers=`` was given.
        work: ``{"samples": [N], "bricks": [N]}`` int32 numpy per ray in view-major order (numba backend; ``None``
            for torch): the volume samples and empty-space checks of each ray, the cost model's work counts.
    """

    rgb: torch.Tensor
    alpha: torch.Tensor
    depth: dict[str, torch.Tensor]
    views: list[int]
    eye_depth: dict[str, torch.Tensor] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    samples: float | None = None
    layers: Layers | None = None
    work: dict[str, np.ndarray] | None = None


def _check_heuristics(heuristics) -> tuple[str, ...]:
    if isinstance(heuristics, str):
        heuristics = (heuristics,)
    hs = tuple(heuristics)
    unknown = [h for h in hs if h not in HEURISTICS]
    if unknown:
        raise ValueError(f"unknown depth heuristic(s) {unknown}; known: {', '.join(HEURISTICS)}")
    return hs


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def check_scene(volume, tf, camera) -> None:
    """The three scene types or a ``TypeError`` naming the wrong one (also used by the VTK peer)."""
    if not isinstance(volume, Volume):
        raise TypeError(f"volume must be an lfnet.volume.Volume; got {type(volume).__name__}")
    if not isinstance(tf, TransferFunction):
        raise TypeError(f"tf must be an lfnet.transfer.TransferFunction; got {type(tf).__name__}")
    if not isinstance(camera, LightFieldCamera):
        raise TypeError(f"camera must be an lfnet.camera.LightFieldCamera; got {type(camera).__name__}")


def _resolve(volume, tf, camera, settings, backend, device, overrides):
    """Checked inputs shared by :func:`render` and :func:`render_rays`: the settings with their overrides, the
    backend (``auto`` resolved) and the device."""
    check_scene(volume, tf, camera)
    if backend not in _BACKENDS:
        raise ValueError(f"backend must be one of {_BACKENDS}; got {backend!r}")
    settings = settings or RenderSettings()
    if overrides:
        settings = RenderSettings(**{**settings.__dict__, **overrides})
    device = torch.device(device) if device is not None else volume.device
    if backend == "auto":
        backend = "numba" if device.type == "cpu" and settings.dtype in ("float32", "float64") else "torch"
    check_marching(volume, camera, settings)  # a step too small for the sample budget: one line, before the work
    return settings, backend, device


@dataclass
class RayResult:
    """What :func:`render_rays` returns (float32, on the render device).

    Attributes:
        rgb: ``[N, 3]`` colour over the background, in the order of the requested rays.
        alpha: ``[N]`` accumulated opacity.
        timings: ``{"prepare": ms, "march": ms}``.
        samples, bricks: ``[N]`` int32 numpy, the work of each ray: volume samples (slabs) evaluated and
            empty-space checks (numba backend; ``None`` for torch). The full render's rays do the same work.
    """

    rgb: torch.Tensor
    alpha: torch.Tensor
    timings: dict[str, float] = field(default_factory=dict)
    samples: np.ndarray | None = None
    bricks: np.ndarray | None = None


def render_rays(
    volume: Volume,
    tf: TransferFunction,
    camera: LightFieldCamera,
    rays,
    *,
    settings: RenderSettings | None = None,
    backend: str = "auto",
    device: torch.device | str | None = None,
    tile: int | None = None,
    **overrides,
) -> RayResult:
    """Ray-cast an arbitrary set of pixels of ``camera``'s views in one parallel pass.

    Same prepared TF tables, occupancy, empty-space skipping, early termination, jitter and sample positions as
    :func:`render`, so each pixel equals the full render's pixel (to float rounding).

    Args:
        rays: flat pixel indices ``view·H·W + y·W + x`` (int, any order; ``[N]``).
        settings, backend, device, overrides: as :func:`render`.
        tile: the numba backend marches the rays grouped by view and ``tile × tile`` screen tile (``None``: the
            default :data:`lfnet.render.numba_marcher.TILE`; ``0``: in the given order).

    Raises:
        ValueError: for indices outside ``[0, V·H·W)`` or bad settings.
    """
    settings, backend, device = _resolve(volume, tf, camera, settings, backend, device, overrides)
    from .numba_marcher import TILE

    tile = TILE if tile is None else int(tile)
    flat = torch.as_tensor(rays, dtype=torch.int64).reshape(-1).cpu()
    n_all = camera.n_views * camera.height * camera.width
    if flat.numel() and (int(flat.min()) < 0 or int(flat.max()) >= n_all):
        raise ValueError(f"ray indices must lie in [0, {n_all}) (view·H·W + y·W + x); got {int(flat.min())}…"
                         f"{int(flat.max())}")  # fmt: skip
    if flat.numel() == 0:
        return RayResult(torch.empty(0, 3, device=device), torch.empty(0, device=device))
    _sync(device)
    t_start = time.perf_counter()
    inputs: MarchInputs = prepare(volume, tf, settings)
    t_prep = time.perf_counter()
    samples = bricks = None
    if backend == "numba":
        from .numba_marcher import march_numba

        # every view's set-up is a few numbers: the kernel sets each ray up from its view, grouped by screen tile
        out = march_numba(inputs, camera, list(range(camera.n_views)), settings, heuristics=(), pixels=flat.numpy(),
                          tile=tile)  # fmt: skip
        rgb, alpha = torch.from_numpy(out.rgb), torch.from_numpy(out.alpha)
        samples, bricks = out.samples, out.bricks
    else:
        from .torch_marcher import march_torch

        hw = camera.height * camera.width
        views, local = torch.unique(flat // hw, return_inverse=True)  # only the views the rays belong to
        pixels = local * hw + flat % hw
        rgb, alpha, _, _ = march_torch(inputs, camera, views.tolist(), settings, device=device, pixels=pixels)
    _sync(device)
    t_march = time.perf_counter()
    return RayResult(
        rgb=rgb.reshape(-1, 3).to(device),
        alpha=alpha.reshape(-1).to(device),
        timings={"prepare": 1e3 * (t_prep - t_start), "march": 1e3 * (t_march - t_prep)},
        samples=samples,
        bricks=bricks,
    )


def render(
    volume: Volume,
    tf: TransferFunction,
    camera: LightFieldCamera,
    views="all",
    step: float | None = None,
    heuristics=("two_layer",),
    *,
    settings: RenderSettings | None = None,
    backend: str = "auto",
    device: torch.device | str | None = None,
    return_eye_depth: bool = False,
    layers: LayerSettings | None = None,
    **overrides,
) -> RenderResult:
    """Ray-cast ``views`` of ``camera`` through ``volume`` under ``tf``.

    Args:
        volume: the scalar volume (world placement per DESIGN §4: longest side 1, centred at the origin).
        tf: transfer function (alpha per unit distance = one voxel along the longest axis).
        camera: the light-field camera grid.
        views: ``"all"``, ``"reference"`` or a list of view indices (rendered together in one pass).
        step: sample spacing in world units (``None``: half a voxel); overrides ``settings.step``.
        heuristics: any subset of :data:`HEURISTICS`; each is returned as a Z-buffer.
        settings: :class:`RenderSettings`; keyword ``overrides`` (e.g. ``early_termination=None``,
            ``preintegrated=False`` for the paper's point sampling, ``jitter=True``) replace fields of it.
        backend: ``"numba"`` (compiled CPU kernel), ``"torch"`` (grid_sample; CPU or CUDA) or ``"auto"``
            (numba on the CPU, torch on CUDA).
        device: where the torch backend runs and where results are returned (default: the volume's device).
        return_eye_depth: also return linear eye depths (for the precision-safe disparity path).
        layers: also split every ray into depth layers (:class:`LayerSettings`; :mod:`lfnet.render.layers`).

    Returns:
        :class:`RenderResult`.

    Raises:
        ValueError: for unknown heuristics/backends or bad settings.
    """
    hs = _check_heuristics(heuristics)
    if step is not None:
        overrides["step"] = step
    settings, backend, device = _resolve(volume, tf, camera, settings, backend, device, overrides)
    idx = camera.resolve_views(views)

    _sync(device)
    t_start = time.perf_counter()
    inputs: MarchInputs = prepare(volume, tf, settings)
    t_prep = time.perf_counter()
    samples = work = None
    V, H, W = len(idx), camera.height, camera.width
    request = None
    if layers is not None:
        if not isinstance(layers, LayerSettings):
            raise TypeError(f"layers must be an lfnet.render.LayerSettings; got {type(layers).__name__}")
        tol = inverse_depth_tolerance(camera, layers.tolerance_px)
        request = (layers.max_layers, min(tol, 1e30), layers.stop_opacity(settings.termination), layers.min_alpha)
    segments = None
    if backend == "numba":
        from .numba_marcher import march_numba

        out = march_numba(inputs, camera, idx, settings, heuristics=hs, layers=request)
        rgb, alpha, segments = torch.from_numpy(out.rgb), torch.from_numpy(out.alpha), out.segments
        eye = torch.from_numpy(out.eye_depth) if out.eye_depth is not None else None
        samples = float(out.samples.mean())
        work = {"samples": out.samples, "bricks": out.bricks}
    else:
        from .torch_marcher import march_torch

        rgb, alpha, eye, segments = march_torch(inputs, camera, idx, settings, device=device, layers=request)
    layered = None
    if segments is not None:
        seg, count = (x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else x for x in segments)
        layered = Layers.from_segments(seg, count, V, H, W).to(device)
    _sync(device)
    t_march = time.perf_counter()

    depth: dict[str, torch.Tensor] = {}
    eye_out: dict[str, torch.Tensor] = {}
    # the per-pixel depth conversion runs in numpy on the host: a few element-wise passes, which in torch would
    # each wake its thread pool (measured: ~100 ms per 256² view on 2 busy cores, 1 ms in numpy)
    eye_np = eye.detach().to("cpu", torch.float64).numpy() if hs else None
    acc_np = alpha.detach().to("cpu").reshape(-1).numpy() if "expected" in hs else None
    for h in hs:
        z = eye_np[HEURISTICS.index(h)]
        if h == "expected":  # the expected depth needs enough opacity to mean anything
            z = np.where(acc_np >= settings.expected_min_alpha, z, np.inf)
        unmet = np.isinf(z)
        ze = np.where(unmet, camera.far, z)
        zb = np.where(unmet, 1.0, camera.eye_to_zbuffer(ze))
        depth[h] = torch.from_numpy(zb.astype(np.float32).reshape(V, 1, H, W)).to(device)
        if return_eye_depth:
            eye_out[h] = torch.from_numpy(ze.astype(np.float32).reshape(V, 1, H, W)).to(device)
    return RenderResult(
        rgb=rgb.to(device),
        alpha=alpha.to(device),
        depth=depth,
        views=idx,
        eye_depth=eye_out,
        timings={"prepare": 1e3 * (t_prep - t_start), "march": 1e3 * (t_march - t_prep)},
        samples=samples,
        layers=layered,
        work=work,
    )


class _CallableModule(types.ModuleType):
    """The type of this package: calling ``lfnet.render(...)`` calls :func:`render` (module docstring)."""

    def __call__(self, *args, **kwargs) -> RenderResult:
        return render(*args, **kwargs)

    @property
    def __signature__(self) -> inspect.Signature:
        return inspect.signature(render)


sys.modules[__name__].__class__ = _CallableModule
