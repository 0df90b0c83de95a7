"""The scene ``lfnet-serve`` explores: one volume, a camera that orbits it, and the three stages of a frame.

A client's view of the scene is a :class:`ViewState` (pose, transfer function, settings); :class:`LiveScene`
turns one into

- a ``warp`` light field: one reference cast (colour, the heuristic's depth and the front, no second cast for
  timing), disparity and the backward warp — the fastest answer;
- a ``refined`` one: the same reference cast *reused*, with selective exact re-casting (``recast``, default
  ``auto``) and the client's layers;
- the ``exact`` one: every view ray-cast, a chunk of rays at a time so that new input cancels it within one
  chunk. It is :func:`lfnet.render.render` of all views of the same camera, as ``lfnet-synth exact=true``
  writes for ground truth (rays are independent, so chunks change no pixel). What the earlier stages already cast
  with the same settings (the full-quality reference views, the refined frame's re-cast pixels) is reused, not
  cast again (:meth:`LiveScene.known_exact`).

Camera orbit (the page's drag and wheel): the pose ``(azimuth, elevation, distance)`` rotates the configured
camera about the volume centre (its target): ``elevation`` about the camera's right axis (positive: the camera
moves up), then ``azimuth`` about its up axis (positive: the camera moves right); ``distance`` is the eye's
distance to the target, and near, far and the convergence plane move with it. ``(0, 0, D0)`` is the configured
camera. A Looking Glass sweep (``display=lkg_*``) scales its baseline with the distance, so it keeps the
device's view cone.

On an OME-Zarr pyramid (``source``, :class:`lfnet.serve.pyramid.PyramidSource`) each stage is cast from the volume
:meth:`LiveScene.volume_for` gives it: input that keeps coming (the drag-level reference, the server's warp) from the
coarse level, always resident; a view held still (the full reference, the refined and exact frames) from the finer
level of the region in view. The exact frame is :func:`lfnet.render.render` of the volume the same state's refined
frame came from, and reuses only pixels cast from that volume object.

TF edits reuse what the volume alone determines: the per-brick intensity ranges behind the occupancy grid and
the gradient volume stay cached on the volume (:func:`lfnet.render.prepare`); only the TF tables and the
occupancy bits are rebuilt.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from lfnet.camera import LightFieldCamera
from lfnet.render import LayerSettings, RenderResult, RenderSettings, render, render_rays
from lfnet.render.layers import grid_reach
from lfnet.synthesis.check import DEFAULT_CHECK_RAYS
from lfnet.synthesis.disparity import choose_depth_path, eye_to_disparity, zbuffer_to_disparity
from lfnet.synthesis.layered_warp import layer_disparities
from lfnet.synthesis.pipeline import SynthesisResult, plan_references, resolve_settings, synthesise
from lfnet.synthesis.planner import plan_synthesis
from lfnet.synthesis.references import nearest_references
from lfnet.synthesis.reliability import ReliabilitySettings
from lfnet.synthesis.result import FRONT_HEURISTIC
from lfnet.synthesis.timing import StageTimer, with_total
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

from .protocol import Settings

__all__ = ["LiveScene", "Pose", "ReferenceCast", "ViewState", "orbit_camera"]


@dataclass(frozen=True)
class Pose:
    """Degrees and world units (see the module docstring)."""

    azimuth: float = 0.0
    elevation: float = 0.0
    distance: float = 1.9

    def to_dict(self) -> dict[str, float]:
        return {"azimuth": self.azimuth, "elevation": self.elevation, "distance": self.distance}


@dataclass(frozen=True)
class ViewState:
    """Everything one client's frames depend on (immutable: a worker thread reads a snapshot)."""

    pose: Pose
    tf: TransferFunction
    settings: Settings


def _rotate(v: np.ndarray, axis: np.ndarray, deg: float) -> np.ndarray:
    """Rodrigues' rotation of ``v`` about the unit ``axis`` by ``deg`` degrees (right-handed)."""
    a = math.radians(deg)
    return v * math.cos(a) + np.cross(axis, v) * math.sin(a) + axis * float(axis @ v) * (1.0 - math.cos(a))


def orbit_camera(base: LightFieldCamera, pose: Pose, keep_cone: bool = False) -> LightFieldCamera:
    """``base`` moved to ``pose`` around its target (module docstring); ``keep_cone`` scales the baseline with
    the distance (a Looking Glass sweep)."""
    target = np.asarray(base.target)
    d0 = np.asarray(base.eye) - target
    dist0 = float(np.linalg.norm(d0))
    d0 = d0 / dist0
    up0, right0 = base.true_up, base.right
    # elevation about the right axis moves the eye towards up; azimuth about up moves it towards right
    d = _rotate(d0, right0, -pose.elevation)
    up = _rotate(up0, right0, -pose.elevation)
    d = _rotate(d, up0, pose.azimuth)
    up = _rotate(up, up0, pose.azimuth)
    shift = pose.distance - dist0
    far = base.far + shift
    near = max(base.near + shift, 1e-3)
    near = near if near < far else 0.5 * far
    return base.with_(
        eye=tuple(float(x) for x in target + pose.distance * d),
        up=tuple(float(x) for x in up),
        near=near,
        far=far,
        convergence=None if base.convergence is None else max(base.convergence + shift, 1e-3),
        baseline=base.baseline * pose.distance / dist0 if keep_cone else base.baseline,
    )


@dataclass
class ReferenceCast:
    """The reference view(s) of one pose, as the page's warp needs them (a ``reference`` frame).

    Attributes:
        camera: the pose's light-field camera.
        views: the reference views' indices (ascending).
        rgba: ``[N, K, 4, H, W]`` float32: each reference's layers, premultiplied colour and opacity (``K = 1``:
            the reference view's colour, opacity 1).
        disparity: ``[N, K, H, W]`` float32: the disparity each layer is warped by (pixels per grid step; unused
            layer slots filled as :func:`lfnet.synthesis.layered_warp.layer_disparities` fills them).
        span: ``[N, K, 2, H, W]`` float32: each layer's disparity at its far and near end (the splat's test of one
            surface; ``None`` for one layer).
        count: ``[N, H, W]`` uint8: the layers each reference pixel holds (``None`` for one layer).
        nearest: per view, the slot in ``views`` of its nearest reference (what the page warps it from).
        render: the cast, reusable by :meth:`LiveScene.refine` (one reference, full quality).
        volume: the volume it was cast from (a pyramid's coarse level or finer region: :meth:`LiveScene.volume_for`).
        lod: the level of detail: ``{"level": "drag"|"full", "step": world units or None, "step_voxels": ...}``.
        ms: stage times (``render_reference``, ``disparity``).
    """

    camera: LightFieldCamera
    views: list[int]
    rgba: torch.Tensor
    disparity: torch.Tensor
    nearest: list[int]
    render: RenderResult
    lod: dict
    ms: dict[str, float]
    span: torch.Tensor | None = None
    count: torch.Tensor | None = None
    volume: Volume | None = None

    @property
    def layers(self) -> int:
        return int(self.rgba.shape[1])


class LiveScene:
    """One volume and its configured camera, rendered in the three stages (module docstring).

    Args:
        volume, tf, camera: the scene as configured (``camera`` is the pose ``(0, 0, D0)``).
        render_settings: the marcher's settings (every stage).
        layout: ``(cols, rows)`` of the quilt a frame is sent as (a Looking Glass device's, or the grid's).
        keep_cone: scale the baseline with the distance (a Looking Glass sweep).
        settings: the initial :class:`Settings` of every client.
        layering, reliability, refine_steps, depth_path: as :func:`lfnet.synthesis.pipeline.synthesise`.
        exact_chunk: views' worth of rays ray-cast per step of the exact stage.
        max_pixels: the most light-field pixels (views × width × height) a scene may have.
        source: an OME-Zarr pyramid's :class:`~lfnet.serve.pyramid.PyramidSource` (``volume`` its coarse level):
            the still stages are cast from the finer level of the region in view; ``None``: ``volume`` for every
            stage.

    Raises:
        ValueError: for a camera over ``max_pixels`` or a layout that does not hold the views.
    """

    def __init__(
        self,
        volume: Volume,
        tf: TransferFunction,
        camera: LightFieldCamera,
        render_settings: RenderSettings,
        *,
        layout: tuple[int, int] | None = None,
        keep_cone: bool = False,
        settings: Settings | None = None,
        layering: LayerSettings | None = None,
        reliability: ReliabilitySettings | None = None,
        refine_steps: int = 0,
        depth_path: str = "auto",
        exact_chunk: int = 8,
        max_pixels: int = 1 << 24,
        source=None,
    ) -> None:
        pixels = camera.n_views * camera.width * camera.height
        if pixels > max_pixels:
            raise ValueError(f"the light field has {camera.n_views} views of {camera.width}x{camera.height} = "
                             f"{pixels} pixels, over max_pixels={max_pixels}: lower camera.width/height or the "
                             f"grid, or raise max_pixels")  # fmt: skip
        self.layout = tuple(layout) if layout is not None else (camera.cols, camera.rows)
        if self.layout[0] * self.layout[1] != camera.n_views:
            raise ValueError(f"a {self.layout[0]}x{self.layout[1]} quilt does not hold {camera.n_views} views")
        if exact_chunk < 1:
            raise ValueError(f"exact_chunk must be >= 1; got {exact_chunk}")
        self.volume, self.tf, self.base_camera = volume, tf, camera
        self.source = source
        self.render_settings = render_settings
        self.keep_cone = keep_cone
        self.settings = settings or Settings()
        self.layering = layering or LayerSettings()
        self.reliability = reliability
        self.refine_steps = int(refine_steps)
        self.depth_path = depth_path
        self.exact_chunk = int(exact_chunk)
        self.pose0 = Pose(0.0, 0.0, float(np.linalg.norm(np.asarray(camera.eye) - np.asarray(camera.target))))
        # one warp buffer for every client: synthesis is serialised and a frame is encoded before the next
        self._buffer = torch.empty(1, camera.n_views, 3, camera.height, camera.width)
        self._plans: dict = {}  # (stage, budget, settings) → (tf, chosen settings, plan)

    def initial_state(self) -> ViewState:
        return ViewState(self.pose0, self.tf, self.settings)

    def camera(self, pose: Pose) -> LightFieldCamera:
        return orbit_camera(self.base_camera, pose, self.keep_cone)

    def volume_for(self, state: ViewState, stage: str) -> Volume:
        """The volume ``state``'s frames at ``stage`` are cast from: ``"drag"`` (the drag-level reference, the server
        warp's frame) or ``"still"`` (the full reference, refined and exact frames). Without a pyramid ``source``,
        :attr:`volume` for both; with one, its coarse level for a drag and the finer region in view when still
        (:meth:`lfnet.serve.pyramid.PyramidSource.volume_for`, which may read it: call it on the worker thread)."""
        if self.source is None:
            return self.volume
        return self.source.volume_for(self.camera(state.pose), stage)

    def is_still(self, state: ViewState, result) -> bool:
        """Whether ``result`` (a :meth:`reference` cast or a synthesis of ``state``) was cast from the volume of
        ``state``'s still stage (:meth:`volume_for`)."""
        return result.volume is self.volume_for(state, "still")

    def _synthesise(self, state: ViewState, stage: str, layers: int | None = None, checked: bool = False,
                    **kwargs) -> SynthesisResult:  # fmt: skip
        """One synthesis of ``state`` from the volume of ``stage`` (:meth:`volume_for`); ``checked``: with its
        prediction and check (the refined frame), else neither (nothing optional between an input and its frame)."""
        s = state.settings
        layers = int(s.layers if layers is None else layers)
        layering = replace(self.layering, max_layers=layers)
        warp_out = self._buffer if layers == 1 else None
        return synthesise(self.volume_for(state, stage), state.tf, self.camera(state.pose),
                          heuristic=s.heuristic, settings=self.render_settings, refine_steps=self.refine_steps,
                          depth_path=self.depth_path, reliability=self.reliability, layers=layers,
                          layering=layering, warp_out=warp_out, split_timing=False,
                          **{"references": s.references, "predict": checked,
                             "check_rays": DEFAULT_CHECK_RAYS if checked else 0, **kwargs})  # fmt: skip

    def plan(self, state: ViewState, stage: str, budget_ms: float):
        """The planner's choice (:mod:`lfnet.synthesis.planner`) for ``stage`` at ``budget_ms``: ``(settings,
        plan)``, planned once per TF and settings at the pose it is first asked at, on that stage's volume (a drag
        re-uses it, and so does a pyramid's next region; the probe alone would cost more than an interactive frame's
        budget)."""
        s = state.settings
        key = (stage, budget_ms, s.heuristic)
        hit = self._plans.get(key)
        if hit is None or hit[0] is not state.tf:
            synth = resolve_settings(None, s.heuristic, {"render": self.render_settings, "budget_ms": budget_ms,
                                                         "refine_steps": self.refine_steps,
                                                         "reliability": self.reliability,
                                                         "depth_path": self.depth_path})  # fmt: skip
            volume = self.volume_for(state, "drag" if stage == "warp" else "still")
            chosen, plan = plan_synthesis(volume, state.tf, self.camera(state.pose), synth, volume.device)
            hit = self._plans[key] = (state.tf, chosen, plan)
        return hit[1], hit[2]

    def _planned(self, state: ViewState, stage: str, budget_ms: float, **kwargs) -> SynthesisResult:
        chosen, plan = self.plan(state, stage, budget_ms)
        res = self._synthesise(state, "drag" if stage == "warp" else "still", layers=chosen.layers,
                               recast=chosen.recast, references=chosen.references, **kwargs)  # fmt: skip
        res.plan = plan
        return res

    def warp(self, state: ViewState) -> SynthesisResult:
        """The warp-only light field (with ``warp_budget_ms``: the planner's choice for it) from the drag stage's
        volume; its reference cast also tracks the front, for :meth:`refine`."""
        if state.settings.warp_budget_ms is not None:
            return self._planned(state, "warp", state.settings.warp_budget_ms, track_front=True)
        return self._synthesise(state, "drag", recast=0, track_front=True)

    def refine(self, state: ViewState, warped: SynthesisResult | ReferenceCast) -> SynthesisResult:
        """Re-cast where the warp of ``warped`` (the same ``state``'s :meth:`warp`, or its full-quality
        :meth:`reference`) is unreliable, reusing its reference cast (with one reference; several are cast
        again, and so is a cast from another volume than the still stage's: a pyramid's coarse level). With
        ``refined_budget_ms``: the planner's choice for that budget, synthesised anew."""
        if state.settings.refined_budget_ms is not None:
            return self._planned(state, "refined", state.settings.refined_budget_ms, checked=True)
        views = warped.views if isinstance(warped, ReferenceCast) else warped.reference_views
        cast = warped.render if isinstance(warped, ReferenceCast) else warped.reference_render
        other = warped.volume is not None and warped.volume is not self.volume_for(state, "still")
        if len(views) > 1 or other or (isinstance(warped, ReferenceCast) and warped.lod["level"] != "full"):
            return self._synthesise(state, "still", recast=state.settings.recast, checked=True)
        return self._synthesise(state, "still", recast=state.settings.recast, reference=cast, references=1,
                                checked=True)  # fmt: skip

    def splat_merge(self, cam: LightFieldCamera) -> float:
        """The splat's merge slack for ``cam`` in disparity per grid step (as the pipeline passes it)."""
        return self.layering.merge_px / max(grid_reach(cam), 1e-12)

    def drag_render_settings(self, drag_step: float) -> RenderSettings:
        """The marcher's settings for a cast at ``drag_step`` voxels (never finer than the configured step)."""
        full = self.render_settings.step if self.render_settings.step is not None else 0.5 * self.volume.unit_distance
        return replace(self.render_settings, step=max(full, float(drag_step) * self.volume.unit_distance))

    def reference(self, state: ViewState, lod: str = "full") -> ReferenceCast:
        """The reference view(s) of ``state`` with the disparity the page warps them by (no warp here).

        ``lod="drag"`` casts at the state's ``drag_step`` and ``drag_scale`` (:class:`Settings`: a coarser step, and
        a camera of the same field of view at a fraction of the resolution, whose disparity is in its own pixels);
        ``"full"`` at the configured step and resolution. A drag-level cast is made from the ``"drag"`` stage's volume,
        a full one from the ``"still"`` stage's (:meth:`volume_for`; they differ on a pyramid only).
        The same cast as :meth:`warp`'s (the heuristic's depth and the front, the same depth path and layers),
        so that :meth:`refine` can reuse a full one.
        """
        s = state.settings
        cam = self.camera(state.pose)
        drag = lod == "drag" and (s.drag_step > 0 or s.drag_scale < 1)
        settings = self.drag_render_settings(s.drag_step) if drag else self.render_settings
        if drag and s.drag_scale < 1:
            size = {k: max(8, round(getattr(cam, k) * s.drag_scale)) for k in ("width", "height")}
            cam = cam.with_(**size)
        volume = self.volume_for(state, "drag" if lod == "drag" else "still")
        timer = StageTimer(volume.device)
        layering = replace(self.layering, max_layers=int(s.layers)) if s.layers > 1 else None
        synth = resolve_settings(None, s.heuristic, {"references": s.references, "render": settings})
        plan = plan_references(volume, state.tf, cam, synth, volume.device, timer)
        views = list(plan.views)
        path = choose_depth_path(cam, torch.float32) if self.depth_path == "auto" else self.depth_path
        tracked = (s.heuristic,) if s.heuristic == FRONT_HEURISTIC else (s.heuristic, FRONT_HEURISTIC)
        with timer("render_reference"):
            ref = render(volume, state.tf, cam, views=views, heuristics=tracked, settings=settings,
                         return_eye_depth=path == "linear", layers=layering)  # fmt: skip
        with timer("disparity"):
            N, H, W = len(views), cam.height, cam.width
            K = 1 if layering is None else layering.max_layers
            rgba = torch.empty(N, K, 4, H, W, dtype=torch.float32)
            disp = torch.empty(N, K, H, W, dtype=torch.float32)
            span = None if layering is None else torch.empty(N, K, 2, H, W, dtype=torch.float32)
            count = None if layering is None else torch.empty(N, H, W, dtype=torch.uint8)
            for k in range(N):
                if path == "linear":
                    d = eye_to_disparity(ref.eye_depth[s.heuristic][k].to(torch.float32), cam)
                else:
                    d = zbuffer_to_disparity(ref.depth[s.heuristic][k], cam)
                d = d.to(torch.float32).cpu()
                if layering is None:
                    rgba[k, 0, :3], rgba[k, 0, 3] = ref.rgb[k].cpu(), 1.0
                    disp[k, 0] = d[0]
                else:
                    lay = ref.layers.view(k)
                    ld, sp = layer_disparities(lay, d, cam)
                    rgba[k, :, :3], rgba[k, :, 3:] = lay.colour[0].cpu(), lay.alpha[0].cpu()
                    disp[k] = ld[:, 0].cpu()
                    span[k] = sp.cpu()
                    count[k] = lay.count[0, 0].cpu().to(torch.uint8)
        nearest = [p[0][0] for p in nearest_references(cam.grid, tuple(views))]
        step = settings.step
        voxels = None if step is None else step / self.volume.unit_distance
        scale = cam.width / self.base_camera.width
        return ReferenceCast(cam, views, rgba, disp, nearest, ref,
                             {"level": "drag" if drag else "full", "step": step, "step_voxels": voxels,
                              "scale": scale, "width": cam.width, "height": cam.height},
                             {k: timer.ms.get(k, 0.0) for k in ("render_reference", "disparity")},
                             span, count, volume)  # fmt: skip

    def known_exact(self, state: ViewState, *results, volume: Volume | None = None,
                    fresh: SynthesisResult | None = None) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        """``(flat [N], rgb [N, 3])``: the pixels of ``state``'s light field (flat ``v·H·W + y·W + x``, ascending, each
        once) that ``results`` (this state's :meth:`reference` casts and :meth:`warp` / :meth:`refine` syntheses)
        already cast exactly with the exact stage's own settings: their reference views, and the pixels a synthesis
        re-cast. A drag-level cast, a synthesis with other render settings, or anything cast from another volume
        object than the exact stage's (``volume``, default :meth:`volume_for` ``"still"``: not a pyramid's coarse
        level, not another region) gives nothing (the exact frame must be :func:`lfnet.render.render` of every view
        of that volume, pixel for pixel). Re-cast pixels are taken from ``fresh`` only (also one of ``results``),
        the synthesis just returned: a synthesis writes them into the warp buffer every client shares, which the
        next synthesis overwrites; the others give their reference views."""
        cam = self.camera(state.pose)
        volume = self.volume_for(state, "still") if volume is None else volume
        hw = cam.height * cam.width
        flats, rgbs = [torch.empty(0, dtype=torch.int64)], [torch.empty(0, 3)]  # only what is known: no full tensor
        for res in results:
            if res is None or res.volume is not volume:
                continue
            if isinstance(res, ReferenceCast):
                if res.lod["level"] != "full" or res.camera != cam:
                    continue
                views, rgb = res.views, res.render.rgb
            else:
                if res.settings is None or (res.settings.render or RenderSettings()) != self.render_settings:
                    continue
                if res.camera is not None and res.camera != cam:
                    continue
                views, rgb = list(res.reference_views), res.reference_render.rgb
                if res is fresh and res.recast_pixels.numel():
                    flat = res.recast_pixels.cpu()
                    flats.append(flat)
                    rgbs.append(res.warped.reshape(cam.n_views, 3, hw)[flat // hw, :, flat % hw].cpu())
            if rgb.shape[0] != len(views):
                continue
            for k, view in enumerate(views):
                flats.append(view * hw + torch.arange(hw))
                rgbs.append(rgb[k].reshape(3, hw).T.cpu())
        flat, rgb = torch.cat(flats), torch.cat([r.to(torch.float32) for r in rgbs])
        order = torch.argsort(flat, stable=True)  # ascending, each pixel once (two results may share a view)
        flat, rgb = flat[order], rgb[order]
        once = torch.ones_like(flat, dtype=torch.bool)
        once[1:] = flat[1:] != flat[:-1]
        return flat[once], rgb[once]

    def exact_chunks(self, state: ViewState, known: torch.Tensor | None = None) -> list[torch.Tensor]:
        """The rays of the exact stage still to cast (flat indices, ascending), in chunks of ``exact_chunk`` views'
        worth of rays; ``known``: the flat indices already cast exactly (:meth:`known_exact`), left out."""
        cam = self.camera(state.pose)
        n = cam.n_views * cam.height * cam.width
        todo = torch.ones(n, dtype=torch.bool)
        if known is not None and known.numel():
            todo[known] = False
        rest = torch.nonzero(todo).reshape(-1)
        size = self.exact_chunk * cam.height * cam.width
        return [rest[i : i + size] for i in range(0, rest.numel(), size)]

    def exact(self, state: ViewState, rays: torch.Tensor, volume: Volume | None = None) -> tuple[torch.Tensor, float]:
        """``(rgb [len(rays), 3], ms)``: those rays (flat indices) ray-cast with the configured settings from
        ``volume`` (default: the still stage's, :meth:`volume_for`)."""
        t0 = time.perf_counter()
        volume = self.volume_for(state, "still") if volume is None else volume
        res = render_rays(volume, state.tf, self.camera(state.pose), rays, settings=self.render_settings)
        return res.rgb.cpu(), 1e3 * (time.perf_counter() - t0)

    @staticmethod
    def stage_ms(res: SynthesisResult) -> dict[str, float]:
        """The synthesis stages of a frame (ms) with their ``total``."""
        return with_total(res.timings)
