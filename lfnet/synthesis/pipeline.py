"""Light-field synthesis: ray-cast one view with a depth heuristic, convert depth to disparity, backward-warp
to every view, optionally add a CNN residual (the paper's Fig. 1).

Every stage is timed by :class:`lfnet.synthesis.timing.StageTimer` under the names of DESIGN §4, each with the
one definition given in :mod:`lfnet.synthesis.timing`.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from lfnet.camera import LightFieldCamera
from lfnet.render import LayerSettings, RenderSettings, render
from lfnet.render.layers import grid_reach
from lfnet.synthesis.check import check_light_field
from lfnet.synthesis.disparity import choose_depth_path, eye_to_disparity, zbuffer_to_disparity
from lfnet.synthesis.layered_warp import layer_disparities, warp_layers
from lfnet.synthesis.multi_reference import synthesise_references
from lfnet.synthesis.plan_rounds import checked_plan
from lfnet.synthesis.planner import plan_synthesis, probe_scene
from lfnet.synthesis.predicted_error import predict_single
from lfnet.synthesis.recast import cast_pixels, select_pixels
from lfnet.synthesis.references import ReferencePlan, auto_references, place_references
from lfnet.synthesis.reliability import reliability_score, score_settings
from lfnet.synthesis.residual import add_residual
from lfnet.synthesis.result import FRONT_HEURISTIC, SynthesisResult
from lfnet.synthesis.settings import SynthesisSettings
from lfnet.synthesis.timing import TIMING_KEYS, StageTimer, median_stages
from lfnet.synthesis.warp import warp_light_field
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

__all__ = [
    "FRONT_HEURISTIC",
    "TIMING_KEYS",
    "SynthesisResult",
    "SynthesisSettings",
    "synthesise",
    "time_synthesis",
    "warp_reference",
]


def warp_reference(
    ref: torch.Tensor,
    zbuffer: torch.Tensor,
    camera: LightFieldCamera,
    refine_steps: int = 0,
    *,
    backend: str = "auto",
    out: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Backward-warp a reference view to every view of ``camera`` from its Z-buffer (eqs. 1–3, then the warp).

    The one place where a stored or rendered reference view becomes a warped light field (training, evaluation
    and timing all call it).

    Args:
        ref: ``[B, 3, H, W]`` reference view(s).
        zbuffer: ``[B, 1, H, W]`` Z-buffer of the reference view, in [0, 1].
        camera: the light-field camera (grid, reference index, intrinsics).
        refine_steps: fixed-point refinement steps of the warp.

    Returns:
        ``(warped [B, V, 3, H, W], disparity [B, 1, H, W])`` (float32).
    """
    disparity = zbuffer_to_disparity(zbuffer, camera).to(torch.float32)
    warped = warp_light_field(ref, disparity, grid=camera.grid, ref_index=camera.reference_index,
                              refine_steps=refine_steps, backend=backend, out=out)  # fmt: skip
    return warped, disparity


def synthesise(
    volume: Volume,
    tf: TransferFunction,
    camera: LightFieldCamera,
    heuristic: str | None = None,
    model: torch.nn.Module | None = None,
    *,
    settings: SynthesisSettings | RenderSettings | None = None,
    device: torch.device | str | None = None,
    warp_out: torch.Tensor | None = None,
    reference=None,
    track_front: bool = False,
    split_timing: bool = True,
    **options,
) -> SynthesisResult:
    """Synthesise the light field of ``camera`` from one ray-cast reference view (or several: ``references``).

    The options are the fields of :class:`lfnet.synthesis.settings.SynthesisSettings`, given as ``settings=`` or,
    as before, as keywords (which replace the fields of a ``settings`` given beside them); ``settings`` may also be
    a :class:`RenderSettings` (the older form: the render settings alone).

    Args:
        volume, tf, camera: the scene (see :func:`lfnet.render.render`).
        heuristic: the depth heuristic (one of :data:`lfnet.render.HEURISTICS`).
        model: an optional residual network (``lfnet.learn.models``): ``out = clamp(warped + model(warped, d), 0, 1)``,
            run after re-casting; re-cast pixels keep their exact colour (:mod:`lfnet.synthesis.residual`).
        settings: the synthesis options, or the render settings of the reference view (and the re-cast rays).

    Options (keywords or fields of ``settings``):
        render: render settings for the reference view(s) and the re-cast rays.
        refine_steps: fixed-point refinement steps of the warp (0: the paper's single read).
        depth_path: ``"zbuffer"`` (the paper's eqs. 1–3), ``"linear"`` (eye depth straight from the marcher) or
            ``"auto"`` (Z-buffer unless its float32 precision would cost more than 0.05 px; then warn and
            use linear depth).
        device: where to run (default: the volume's device).
        warp_out: a preallocated ``[1, V, 3, H, W]`` buffer for the CPU warp (interactive use; single depth only).
        recast: ``0`` (the warp alone), a fraction in (0, 1] of the non-reference pixels to ray-cast exactly,
            highest reliability score first (``1.0`` ray-casts every view), or ``"auto"`` (every pixel whose score
            is ≥ 1); see :mod:`lfnet.synthesis.recast`.
        reliability: the thresholds of the reliability terms (:class:`lfnet.synthesis.reliability.ReliabilitySettings`).
        layers: ``K``, the most depth layers per reference ray (1–8; :mod:`lfnet.render.layers`); ``1`` is the
            single-depth synthesis above, unchanged. With ``K > 1`` every layer is warped by its own disparity
            and the layers are composited in each view (:mod:`lfnet.synthesis.layered_warp`); the re-cast score's
            transparency term then sees only what the layers leave: each pixel's largest in-layer disparity span.
        layering: the other layer settings (tolerance, transmittance floor; ``max_layers`` is set from ``layers``).
        references: ``1`` (one reference view, the synthesis above, unchanged), ``N`` reference views placed to
            minimise the largest distance from a view to its nearest one, or ``"auto"`` (N from the scene's
            disparity spread); each target view blends the warps of its nearest references by their reliability
            (:mod:`lfnet.synthesis.references`, :mod:`lfnet.synthesis.blend`).
        mask (``mask_model``): a learned reliability mask (:func:`lfnet.learn.mask.load_mask`) that ranks the pixels to
            re-cast instead of the analytic score (``None``: the analytic score).
        reference: the :class:`lfnet.render.RenderResult` of an earlier call's reference cast
            (``SynthesisResult.reference_render``) of the same volume, TF, camera and settings, to reuse instead
            of casting again (``render_reference`` is then 0). It must hold what this call needs: the
            heuristic's depth, the front (``first_hit``) when re-casting, the layers when ``layers > 1`` and eye
            depths on the linear depth path.
        track_front: also track the front (``first_hit``) without re-casting, so that a later call with
            ``recast`` can reuse this call's reference cast (interactive refinement).
        split_timing: cast the reference a second time, colour only, to split ``depth_heuristic`` out of
            ``render_reference`` (the benchmarks); ``False`` casts once and reports the whole cast as
            ``render_reference`` (interactive use).
    """
    s = resolve_settings(settings, heuristic, options)
    device = torch.device(device) if device is not None else volume.device
    if s.target_psnr is not None or s.budget_ms is not None or s.layers == "auto":
        if reference is not None:
            raise ValueError("reusing a reference cast (reference=...) needs fixed layers and no plan")
        return _planned(volume, tf, camera, s, model, device, warp_out, track_front, split_timing)
    res = _synthesise_fixed(volume, tf, camera, s, model, device, warp_out, reference, track_front, split_timing)
    return attach_check(res, volume, tf, camera, s, device)


def attach_check(res: SynthesisResult, volume, tf, camera, s: SynthesisSettings, device, seed: int = 0):
    """Record the settings on ``res`` and, with ``check_rays``, its check (:mod:`lfnet.synthesis.check`: not a
    stage, its time is its own)."""
    res.settings = s
    if s.check_rays:
        res.check = check_light_field(res, volume, tf, camera, s.check_rays, seed=seed, render=s.render,
                                      backend=s.render_backend, device=device)  # fmt: skip
    return res


def _synthesise_fixed(volume, tf, camera, s, model, device, warp_out, reference, track_front, split_timing):
    """One synthesis with fixed settings (no plan): :func:`synthesise`'s body."""
    timer = StageTimer(device)
    path = choose_depth_path(camera, torch.float32) if s.depth_path == "auto" else s.depth_path
    plan = plan_references(volume, tf, camera, s, device, timer)
    if plan.count > 1:
        if reference is not None:
            raise ValueError("reusing a reference cast (reference=...) needs references=1")
        return synthesise_references(volume, tf, camera, s, plan, model=model, device=device, timer=timer,
                                     path=path, split_timing=split_timing)  # fmt: skip
    heuristic, settings, refine_steps, recast = s.heuristic, s.render, s.refine_steps, s.recast
    render_backend, warp_backend, reliability, mask_model = s.render_backend, s.warp_backend, s.reliability, s.mask
    layering = s.layer_settings()
    # the reliability score's transparency term needs where each reference ray starts to pick up opacity
    front = bool(recast) or track_front or s.predict
    tracked = (heuristic,) if not front or heuristic == FRONT_HEURISTIC else (heuristic, FRONT_HEURISTIC)

    def cast(heuristics, split=None):
        eye = path == "linear" and bool(heuristics)
        return render(volume, tf, camera, views="reference", heuristics=heuristics, settings=settings,
                      backend=render_backend, device=device, return_eye_depth=eye, layers=split)  # fmt: skip

    colour_only = (lambda: cast(())) if split_timing else None
    if reference is not None:
        ref = _check_reuse(reference, tracked, layering, path)
    elif layering is None:
        ref = timer.reference_cast(lambda: cast(tracked), colour_only)
    else:
        heuristic_only = (lambda: cast(tracked)) if split_timing else None
        ref = timer.reference_cast(lambda: cast(tracked, layering), colour_only, heuristic_only)
    zb = ref.depth[heuristic][0]  # [1, H, W]
    layer_disp = None
    with timer("disparity"):
        if path == "linear":
            disparity = eye_to_disparity(ref.eye_depth[heuristic][0].to(torch.float32), camera)
        else:
            disparity = zbuffer_to_disparity(zb, camera)
        disparity = disparity.to(torch.float32)
        if layering is not None:  # layers carry linear eye depth: no Z-buffer round trip
            layer_disp, layer_span = layer_disparities(ref.layers, disparity, camera)
    with timer("warp"):
        if layering is None:
            warped = warp_light_field(ref.rgb[0][None], disparity[None], grid=camera.grid,
                                      ref_index=camera.reference_index, refine_steps=refine_steps,
                                      backend=warp_backend, out=warp_out)[0]  # fmt: skip
        else:
            bg = (settings or RenderSettings()).background
            merge = layering.merge_px / max(grid_reach(camera), 1e-12)
            warped = warp_layers(ref.layers, layer_disp, camera.grid, camera.reference_index, refine_steps, bg,
                                 method=layering.warp, span=layer_span, merge=merge, backend=warp_backend)  # fmt: skip
    flat, exact, cost = torch.empty(0, dtype=torch.int64), None, {}
    if recast:
        with timer("recast"):
            t0 = time.perf_counter()
            front = zbuffer_to_disparity(ref.depth[FRONT_HEURISTIC][0], camera).to(torch.float32)
            if mask_model is not None:  # trained on single-depth warps: it sees the heuristic's front
                score = mask_model.score(warped, ref.rgb[0], disparity, front, camera.grid)
            else:
                if layering is not None:  # what the layers leave misplaced: their largest in-layer span
                    front = disparity + (layer_span[:, 1] - layer_span[:, 0]).amax(dim=0, keepdim=True)
                terms = score_settings(reliability, ranking_only=recast != "auto")
                score = reliability_score(disparity, camera.grid, front, ref.alpha[0], terms, ref.rgb[0], warped=warped)
            t1 = time.perf_counter()
            flat = select_pixels(score, recast, camera.reference_view)
            cost = {"score_ms": 1e3 * (t1 - t0), "select_ms": 1e3 * (time.perf_counter() - t1)}
            exact = cast_pixels(volume, tf, camera, flat, warped, cost, settings=settings, backend=render_backend,
                                device=device)  # fmt: skip
    predicted = None
    if s.predict:  # not a stage: the synthesis' own time stays comparable with and without it
        front_d = zbuffer_to_disparity(ref.depth[FRONT_HEURISTIC][0], camera).to(torch.float32)
        if layering is not None:
            front_d = disparity + (layer_span[:, 1] - layer_span[:, 0]).amax(dim=0, keepdim=True)
        predicted = predict_single(ref.rgb[0], disparity, front_d, ref.alpha[0], camera.grid, recast_pixels=flat,
                                   layers=layering is not None, reliability=reliability)  # fmt: skip
    out = warped
    if model is not None:
        with timer("cnn"):
            out = add_residual(model, warped, disparity, device, flat, exact)
    V, H, W = camera.n_views, camera.height, camera.width
    return SynthesisResult(
        predicted=predicted,
        lightfield=out,
        disparity=disparity,
        reference=ref.rgb[0],
        zbuffer=zb,
        warped=warped,
        timings=timer.stages(),
        depth_path=path,
        recast_pixels=flat,
        recast_fraction=flat.numel() / max(1, (V - 1) * H * W),
        reference_casts=list(timer.casts),
        layers=None if layering is None else ref.layers,
        layer_disparity=layer_disp,
        reference_render=ref,
        references=plan.to_dict(),
        reference_views=plan.views,
        recast_cost=cost,
        camera=camera,
        tf=tf,
        volume=volume,
    )


def _planned(volume, tf, camera, s, model, device, warp_out, track_front, split_timing) -> SynthesisResult:
    """``layers=auto`` alone, or a plan (:mod:`lfnet.synthesis.planner`) checked by its rounds
    (:mod:`lfnet.synthesis.plan_rounds`): probe, choose, synthesise, check; the probe's time (cast, warp and
    predictions) joins ``render_reference``, as ``references=auto``'s probe does."""
    call = {"model": model, "warp_out": warp_out, "track_front": track_front, "split_timing": split_timing}
    if s.target_psnr is None and s.budget_ms is None:
        t0 = time.perf_counter()
        probe = probe_scene(volume, tf, camera, s, device)
        probe_ms = 1e3 * (time.perf_counter() - t0)
        res = synthesise(volume, tf, camera, settings=s.replace(layers=probe.layers), device=device, **call)
    else:
        res, probe_ms = checked_plan(synthesise, plan_synthesis, volume, tf, camera, s, device, **call)
    res.timings["render_reference"] = res.timings.get("render_reference", 0.0) + probe_ms
    return res


def _check_reuse(ref, tracked: tuple[str, ...], layering: LayerSettings | None, path: str):
    """``ref`` (an earlier reference cast) when it holds what this synthesis needs, else a ``ValueError``."""
    missing = [h for h in tracked if h not in ref.depth]
    if missing:
        raise ValueError(f"the reused reference cast lacks the depth of {missing} (cast it with track_front=True)")
    if layering is not None and ref.layers is None:
        raise ValueError("the reused reference cast has no layers, but layers > 1 was asked for")
    if layering is None and ref.layers is not None:
        raise ValueError("the reused reference cast has layers, but layers=1 was asked for")
    if path == "linear" and tracked[0] not in ref.eye_depth:
        raise ValueError("the reused reference cast has no eye depth for the linear depth path")
    return ref


def resolve_settings(settings, heuristic: str | None, options: dict) -> SynthesisSettings:
    """The :class:`SynthesisSettings` of one call: ``settings`` (or the defaults, or a :class:`RenderSettings` as
    the ``render`` field), with ``heuristic`` and the keyword ``options`` replacing its fields."""
    if isinstance(settings, SynthesisSettings):
        base = settings
    elif settings is None or isinstance(settings, RenderSettings):
        base = SynthesisSettings(render=settings)
    else:
        raise TypeError(f"settings must be a SynthesisSettings or a RenderSettings; got {type(settings).__name__}")
    changes = dict(options)
    if "mask_model" in changes:  # the older keyword's name
        changes["mask"] = changes.pop("mask_model")
    if heuristic is not None:
        changes["heuristic"] = heuristic
    return base.replace(**changes) if changes else base


def plan_references(volume, tf, camera: LightFieldCamera, s: SynthesisSettings, device, timer: StageTimer):
    """The reference views of one synthesis (:mod:`lfnet.synthesis.references`); ``auto`` first casts a probe of
    the centre reference at a quarter of the resolution (timed as ``render_reference``)."""
    if s.references == 1:
        return ReferencePlan((camera.reference_view,), (1, 1), {"mode": "fixed", "max_distance": None})
    if s.references != "auto":
        return place_references(camera.grid, s.references)
    probe = camera.with_(width=max(8, camera.width // 4), height=max(8, camera.height // 4))
    with timer("render_reference"):
        cast = render(volume, tf, probe, views="reference", heuristics=(s.heuristic,), settings=s.render,
                      backend=s.render_backend, device=device)  # fmt: skip
    zb = cast.depth[s.heuristic][0]
    met = zb < 1.0
    spread = 0.0
    if int(met.sum()) >= 2:
        d = zbuffer_to_disparity(zb[met].double(), probe).cpu().numpy() * (camera.width / probe.width)
        lo, hi = np.percentile(d, [1.0, 99.0])
        spread = float(hi - lo)
    return auto_references(camera.grid, spread)


def time_synthesis(volume: Volume, tf: TransferFunction, camera: LightFieldCamera, repeats: int = 3, **kwargs):
    """Median stage times (ms, :data:`lfnet.synthesis.timing.STAGE_KEYS`) of ``repeats`` calls of
    :func:`synthesise` after one warm-up call; ``kwargs`` go to :func:`synthesise`.

    Returns:
        ``(stages, result)``: the medians and the last call's :class:`SynthesisResult`.
    """
    res = synthesise(volume, tf, camera, **kwargs)
    runs, casts = [], []
    for _ in range(max(1, int(repeats))):
        res = synthesise(volume, tf, camera, **kwargs)
        runs.append(res.timings)
        casts += res.reference_casts
    return median_stages(runs, casts), res
