"""Side-by-side timing of every stage, and of VTK's CPU ray caster on the same scene (``lfnet-bench``).

All numbers of one ``bench.json`` come from one run on one machine: medians over ``repeats`` calls after a
warm-up (the first call compiles the CPU kernels; :mod:`lfnet.bench.timing`, ``spread_ms`` their ``[min, max]``;
the synthesis stages are :func:`lfnet.synthesis.pipeline.time_synthesis`'s medians). VTK runs in a separate
process so that neither library's idle worker threads steal the cores from the other while it is being timed.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import statistics
from collections.abc import Callable

import hydra.utils
import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf

from lfnet.bench.timing import time_call
from lfnet.camera import LightFieldCamera
from lfnet.config.scene import build_camera, build_settings, build_synthesis, build_tf, build_volume
from lfnet.jsonio import write_json
from lfnet.lightfield import view_offsets
from lfnet.metrics import psnr, summarise
from lfnet.render import HEURISTICS, default_step, render
from lfnet.synthesis.pipeline import time_synthesis
from lfnet.synthesis.settings import SynthesisSettings
from lfnet.synthesis.timing import TIMING_KEYS, paired_difference_ms
from lfnet.synthesis.warp import warp_light_field

__all__ = ["benchmark_scene", "nominal_samples_per_ray", "plain_grid_sample_warp", "run_benchmark"]


def nominal_samples_per_ray(volume, camera: LightFieldCamera, step: float, view: int | None = None) -> float:
    """Mean number of lattice samples inside the volume box per ray of a view: the work a marcher without
    empty-space skipping or early termination does (the denominator of "effective samples/s")."""
    rays = camera.rays([camera.reference_view if view is None else view], dtype=torch.float64)
    ez, ey, ex = volume.extent
    lo = torch.tensor([-ex / 2, -ey / 2, -ez / 2], dtype=torch.float64)
    t0, t1 = rays.t_min.clone(), rays.t_max.clone()
    for ax in range(3):
        d = rays.directions[:, ax]
        o = rays.origins[:, ax]
        safe = torch.where(d.abs() < 1e-15, torch.full_like(d, 1e-15), d)
        a, b = (lo[ax] - o) / safe, (-lo[ax] - o) / safe
        t0, t1 = torch.maximum(t0, torch.minimum(a, b)), torch.minimum(t1, torch.maximum(a, b))
    n = (torch.floor(t1 / step) - torch.ceil(t0 / step) + 1).clamp(min=0)
    return float(n.mean())


def plain_grid_sample_warp(ref: torch.Tensor, disparity: torch.Tensor, grid) -> torch.Tensor:
    """The straightforward batched warp (grid built per call, input expanded per view): the baseline."""
    B, C, H, W = ref.shape
    s = view_offsets(grid, dtype=ref.dtype)
    V = s.shape[0]
    ys, xs = torch.meshgrid(torch.arange(H, dtype=ref.dtype), torch.arange(W, dtype=ref.dtype), indexing="ij")
    gx = xs + disparity[:, 0, None] * s[None, :, 0, None, None]
    gy = ys + disparity[:, 0, None] * s[None, :, 1, None, None]
    g = torch.stack([2 * gx / (W - 1) - 1, 2 * gy / (H - 1) - 1], dim=-1).reshape(B * V, H, W, 2)
    inp = ref[:, None].expand(B, V, C, H, W).reshape(B * V, C, H, W)
    out = F.grid_sample(inp, g, mode="bilinear", padding_mode="border", align_corners=True)
    return out.view(B, V, C, H, W)


def _vtk_worker(scene_cfg: dict, camera_cfg: dict, step: float, repeats: int, queue) -> None:
    """Runs in a fresh process: VTK's reference view (repeated) and full light field, images back as uint8."""
    try:
        from lfnet.peer.vtk_renderer import render_vtk

        volume = build_volume(scene_cfg["volume"])
        tf = build_tf(scene_cfg.get("tf", {}), volume)
        camera = build_camera(camera_cfg)
        view_ms = []
        for _ in range(max(1, repeats)):
            r = render_vtk(volume, tf, camera, views="reference", step=step)
            view_ms.append(r.ms_per_view)
        full = render_vtk(volume, tf, camera, views="all", step=step)
        rgb = (full.rgb.clamp(0, 1) * 65535).round().to(torch.int32).numpy().astype(np.uint16)
        queue.put({"view_ms": statistics.median(view_ms), "lightfield_ms": full.ms_total,
                   "rgb16": rgb, "version": full.vtk_version, "threads": full.threads})  # fmt: skip
    except Exception as exc:  # reported, not raised: the benchmark goes on without VTK
        queue.put({"error": f"{type(exc).__name__}: {exc}"})


def run_vtk(scene_cfg: dict, camera_cfg: dict, step: float, repeats: int, timeout_s: float = 900) -> dict:
    """Time VTK in a separate process (spawned: no threads or state shared with this one)."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_vtk_worker, args=(scene_cfg, camera_cfg, step, repeats, queue))
    proc.start()
    try:
        out = queue.get(timeout=timeout_s)
    except Exception as exc:
        out = {"error": f"VTK worker gave no result ({type(exc).__name__})"}
    proc.join(timeout=30)
    if "rgb16" in out:
        out["rgb"] = torch.from_numpy(out.pop("rgb16").astype(np.float32) / 65535.0)
    return out


def _scene(scene_cfg: dict, camera_cfg: dict, render_cfg: dict, step_voxels: float | None, device):
    """The scene and its settings, the step made explicit (in world units)."""
    volume = build_volume(scene_cfg["volume"]).to(device)
    tf = build_tf(scene_cfg.get("tf", {}), volume)
    camera = build_camera(camera_cfg)
    settings = build_settings(render_cfg)
    if step_voxels is not None:
        settings = dataclasses.replace(settings, step=step_voxels * volume.unit_distance)
    if settings.step is None:
        settings = dataclasses.replace(settings, step=default_step(volume))
    return volume, tf, camera, settings


def _warp_variants(ref_rgb, disparity, camera, repeats: int, device, spread: dict) -> dict:
    """The warp with a reused buffer (what synthesis does), allocating, through kornia, and the plain baseline
    (medians; ``spread`` gets each one's ``[min, max]``)."""
    buf = torch.empty(1, camera.n_views, 3, camera.height, camera.width) if device.type == "cpu" else None
    grid = camera.grid
    calls = {
        "warp_ms": lambda: warp_light_field(ref_rgb, disparity, grid, out=buf),
        "warp_alloc_ms": lambda: warp_light_field(ref_rgb, disparity, grid),
        "warp_kornia_ms": lambda: warp_light_field(ref_rgb, disparity, grid, backend="kornia"),
        "warp_plain_grid_sample_ms": lambda: plain_grid_sample_warp(ref_rgb, disparity, grid),
    }
    out = {}
    for key, fn in calls.items():
        t = time_call(fn, repeats, device=device)
        out[key], spread[key] = t.median, [t.min, t.max]
    return out


def _vtk_comparison(scene_cfg, camera_cfg, step, repeats, full_rgb, ms_view, ms_lightfield, ms_synth) -> dict:
    """VTK's view and light-field times next to ours, and how well the two renders agree (PSNR)."""
    v = run_vtk(scene_cfg, camera_cfg, step, repeats)
    if "error" in v:
        return {"vtk_error": v["error"]}
    p = psnr(full_rgb.cpu(), v["rgb"])
    agree = summarise(p)  # identical views (PSNR +inf) are left out and counted; none left: null and the reason
    finite = p[torch.isfinite(p)]
    return {
        "vtk_version": v["version"],
        "vtk_threads": v["threads"],
        "vtk_view_ms": v["view_ms"],
        "vtk_lightfield_ms": v["lightfield_ms"],
        "vtk_psnr": agree.to_dict()["mean"],
        **({"vtk_psnr_reason": agree.reason} if agree.n == 0 else {}),
        "vtk_psnr_min": float(finite.min()) if finite.numel() else None,
        "ratio_view_lfnet_over_vtk": ms_view / v["view_ms"],
        "ratio_lightfield_lfnet_over_vtk": ms_lightfield / v["lightfield_ms"],
        "speedup_vs_vtk": v["lightfield_ms"] / ms_synth,
    }


def benchmark_scene(
    scene_cfg: dict,
    camera_cfg: dict,
    render_cfg: dict,
    repeats: int = 5,
    vtk: bool = True,
    cnn: torch.nn.Module | None = None,
    device: torch.device | str = "cpu",
    step_voxels: float | None = None,
    log: Callable[[str], None] = print,
    synthesis: SynthesisSettings | None = None,
) -> dict:
    """Time one scene's stages side by side (``docs/benchmarks.md``); ``synthesis``: the synthesis options
    (``conf/synthesis/default.yaml``; its render settings are the scene's).

    ``stages_ms`` are the medians of the pipeline's own stage timer (:func:`lfnet.synthesis.pipeline.
    time_synthesis`, the one definition of every stage), without and with the CNN; ``heuristics_ms`` adds what
    tracking each heuristic costs (paired differences), the warp variants and VTK come next to them.
    """
    device = torch.device(device)
    volume, tf, camera, settings = _scene(scene_cfg, camera_cfg, render_cfg, step_voxels, device)
    out: dict = {"volume": volume.name, "shape": list(volume.shape), "tf": tf.name}

    def ref_render(heuristics=("two_layer",)):
        return render(volume, tf, camera, views="reference", heuristics=heuristics, settings=settings, device=device)

    log(f"[{volume.name}] synthesis stages ...")
    buf = torch.empty(1, camera.n_views, 3, camera.height, camera.width) if device.type == "cpu" else None
    options = (synthesis or SynthesisSettings()).replace(render=settings)
    stages, res = time_synthesis(volume, tf, camera, repeats, settings=options, device=device, warp_out=buf)
    synth_ms = stages["total"]
    cnn_ms = 0.0
    if cnn is not None:
        with_cnn, _ = time_synthesis(volume, tf, camera, max(1, repeats // 2), model=cnn, settings=options,
                                     device=device, warp_out=buf)  # fmt: skip
        cnn_ms = with_cnn["cnn"]
    heur_ms = {h: paired_difference_ms(lambda: ref_render(()), lambda h=h: ref_render((h,)), repeats, device)
               for h in HEURISTICS}  # fmt: skip
    ref = ref_render(("two_layer",))
    log(f"[{volume.name}] full light field ({camera.n_views} views) ...")
    full_t = time_call(
        lambda: render(volume, tf, camera, views="all", heuristics=(), settings=settings, device=device),
        max(1, repeats // 2), device=device,
    )  # fmt: skip
    full_ms = full_t.median
    spread = {"full_render": [full_t.min, full_t.max]}  # [min, max] of the repeats behind a median
    full = render(volume, tf, camera, views="all", heuristics=(), settings=settings, device=device)
    n_rays_view = camera.width * camera.height
    nominal = nominal_samples_per_ray(volume, camera, settings.step)
    out.update(
        stages_ms={**{k: stages[k] for k in TIMING_KEYS}, "cnn": cnn_ms, "full_render": full_ms},
        heuristics_ms=heur_ms,
        synthesis_ms=synth_ms,
        speedup_no_cnn=full_ms / synth_ms,
        speedup_with_cnn=full_ms / (synth_ms + cnn_ms) if cnn is not None else None,
        samples_per_ray_nominal=nominal,
        samples_per_ray_evaluated=ref.samples,
        marcher_effective_msamples_per_s=n_rays_view * nominal / (stages["render_reference"] * 1e3),
        lightfield_effective_msamples_per_s=camera.n_views * n_rays_view * nominal / (full_ms * 1e3),
        **_warp_variants(res.reference[None], res.disparity[None], camera, repeats, device, spread),
        step_world=settings.step,
        step_voxels=settings.step / volume.unit_distance,
    )
    out["spread_ms"] = spread
    if device.type == "cpu":
        out["torch_marcher_view_ms"] = time_call(
            lambda: render(volume, tf, camera, views="reference", heuristics=(), settings=settings, backend="torch"), 1
        ).median
    if vtk:
        log(f"[{volume.name}] VTK (separate process) ...")
        out.update(_vtk_comparison(scene_cfg, camera_cfg, settings.step, repeats, full.rgb,
                                   stages["render_reference"], full_ms, synth_ms))  # fmt: skip
        if "vtk_error" in out:
            log(f"  VTK unavailable: {out['vtk_error']}")
    return out


def run_benchmark(cfg: DictConfig) -> dict:
    """Run the benchmark described by ``cfg`` (``conf/bench.yaml``) and write ``bench.json``."""
    from lfnet.config.hydra import output_dir
    from lfnet.evaluation.provenance import environment

    out = output_dir(cfg)
    device = torch.device(cfg.device)
    camera_cfg = OmegaConf.to_container(cfg.camera, resolve=True)
    render_cfg = OmegaConf.to_container(cfg.render, resolve=True)
    scenes = OmegaConf.to_container(cfg.scenes, resolve=True)
    if cfg.get("only"):
        if cfg.only not in scenes:
            raise ValueError(f"unknown scene {cfg.only!r}; known: {', '.join(scenes)}")
        scenes = {cfg.only: scenes[cfg.only]}
    cnn = None
    if cfg.get("cnn"):
        cnn = hydra.utils.get_class(cfg.cnn)(grid=(camera_cfg["rows"], camera_cfg["cols"])).to(device).eval()
    steps = list(cfg.step_voxels) if cfg.get("step_voxels") else [None]
    results: dict = {"scenes": {}}
    for name, scene in scenes.items():
        for sv in steps:
            key = name if sv is None else f"{name}@{sv:g}vox"
            results["scenes"][key] = benchmark_scene(
                scene,
                camera_cfg,
                render_cfg,
                repeats=int(cfg.repeats),
                vtk=bool(cfg.vtk),
                cnn=cnn,
                device=device,
                step_voxels=sv,
                synthesis=build_synthesis(cfg),
            )
            write_json(out / "bench.json", results)  # nothing lost if interrupted
    first = next(iter(results["scenes"].values()))
    results.update({k: v for k, v in first.items() if k not in ("volume", "shape", "tf")})
    results.update(environment(device))
    results["config"] = {
        "size": [camera_cfg["height"], camera_cfg["width"]],
        "grid": [camera_cfg["rows"], camera_cfg["cols"]],
        "samples_per_ray": first["samples_per_ray_nominal"],
        "step_voxels": first["step_voxels"],
        "volume": first["volume"],
        "volume_shape": first["shape"],
        "cnn": cfg.get("cnn"),
        "repeats": int(cfg.repeats),
    }
    write_json(out / "bench.json", results)
    print(_table(results))
    print(f"wrote {out / 'bench.json'}")
    return results


def _table(results: dict) -> str:
    rows = ["scene | ref view ms | LF ms | synth ms | warp ms | speed-up | VTK view ms | VTK LF ms | vs VTK | PSNR"]
    for k, r in results["scenes"].items():
        rows.append(" | ".join([
            k, f"{r['stages_ms']['render_reference']:.1f}", f"{r['stages_ms']['full_render']:.0f}",
            f"{r['synthesis_ms']:.1f}", f"{r['warp_ms']:.1f}", f"{r['speedup_no_cnn']:.1f}x",
            f"{r.get('vtk_view_ms', float('nan')):.1f}", f"{r.get('vtk_lightfield_ms', float('nan')):.0f}",
            f"{r.get('speedup_vs_vtk', float('nan')):.1f}x", f"{r.get('vtk_psnr') or float('nan'):.1f}",
        ]))  # fmt: skip
    return "\n".join(rows)
