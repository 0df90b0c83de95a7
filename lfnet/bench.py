"""Side-by-side timing of every stage, and of VTK's CPU ray caster on the same scene (``lfnet-bench``).

All numbers of one ``bench.json`` come from one run on one machine: medians over ``repeats`` calls after a
warm-up (the first call compiles the CPU kernels). VTK runs in a separate process so that neither library's
idle worker threads steal the cores from the other while it is being timed.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from lfnet.camera import LightFieldCamera
from lfnet.disparity import zbuffer_to_disparity
from lfnet.lightfield import view_offsets
from lfnet.metrics import psnr
from lfnet.pipeline import synthesise
from lfnet.render import HEURISTICS, RenderSettings, render
from lfnet.scene import build_camera, build_settings, build_tf, build_volume
from lfnet.warp import warp_light_field

__all__ = ["benchmark_scene", "median_ms", "nominal_samples_per_ray", "paired_difference_ms", "plain_grid_sample_warp"]


def median_ms(fn: Callable[[], object], repeats: int, device: torch.device | None = None) -> float:
    """Median wall time of ``fn()`` in ms over ``repeats`` calls (after one untimed warm-up call)."""

    def sync():
        if device is not None and device.type == "cuda":
            torch.cuda.synchronize(device)

    fn()
    times = []
    for _ in range(max(1, repeats)):
        sync()
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(times)


def paired_difference_ms(
    base: Callable[[], object], other: Callable[[], object], repeats: int, device: torch.device | None = None
) -> float:
    """Median over interleaved pairs of ``time(other) − time(base)`` in ms (after one warm-up of each)."""
    base()
    other()
    diffs = []
    for _ in range(max(3, repeats)):
        diffs.append(median_ms(other, 1, device) - median_ms(base, 1, device))
    return statistics.median(diffs)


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
) -> dict:
    """Time one scene's stages side by side. See :mod:`lfnet.bench` and ``docs/benchmarks.md``."""
    device = torch.device(device)
    volume = build_volume(scene_cfg["volume"]).to(device)
    tf = build_tf(scene_cfg.get("tf", {}), volume)
    camera = build_camera(camera_cfg)
    settings = build_settings(render_cfg)
    if step_voxels is not None:
        settings = RenderSettings(**{**settings.__dict__, "step": step_voxels * volume.unit_distance})
    step = settings.step if settings.step is not None else 0.5 * volume.unit_distance
    settings = RenderSettings(**{**settings.__dict__, "step": step})
    n_rays_view = camera.width * camera.height
    out: dict = {"volume": volume.name, "shape": list(volume.shape), "tf": tf.name}

    def ref_render(heuristics=("two_layer",)):
        return render(volume, tf, camera, views="reference", heuristics=heuristics, settings=settings, device=device)

    log(f"[{volume.name}] reference view ...")
    # each heuristic's cost is inside the marching loop: time the colour-only render and the render with the
    # heuristic in interleaved pairs and take the median of the differences (robust to a drifting machine)
    ms_ref_plain = median_ms(lambda: ref_render(()), repeats, device)
    heur_ms = {h: paired_difference_ms(lambda: ref_render(()), lambda h=h: ref_render((h,)), repeats, device)
               for h in HEURISTICS}  # fmt: skip
    res = ref_render(("two_layer",))
    zb = res.depth["two_layer"]
    disp_ms = median_ms(lambda: zbuffer_to_disparity(zb, camera), repeats, device)
    disparity = zbuffer_to_disparity(zb, camera).float()
    ref_rgb = res.rgb
    buf = torch.empty(1, camera.n_views, 3, camera.height, camera.width) if device.type == "cpu" else None
    warp_ms = median_ms(lambda: warp_light_field(ref_rgb, disparity, camera.grid, out=buf), repeats, device)
    warp_alloc_ms = median_ms(lambda: warp_light_field(ref_rgb, disparity, camera.grid), repeats, device)
    warp_kornia_ms = median_ms(lambda: warp_light_field(ref_rgb, disparity, camera.grid, backend="kornia"),
                               repeats, device)  # fmt: skip
    warp_plain_ms = median_ms(lambda: plain_grid_sample_warp(ref_rgb, disparity, camera.grid), repeats, device)
    cnn_ms = 0.0
    if cnn is not None:
        warped = warp_light_field(ref_rgb, disparity, camera.grid)
        with torch.no_grad():
            cnn_ms = median_ms(lambda: cnn(warped, disparity), max(1, repeats // 2), device)
    log(f"[{volume.name}] full light field ({camera.n_views} views) ...")
    full_ms = median_ms(
        lambda: render(volume, tf, camera, views="all", heuristics=(), settings=settings, device=device),
        max(1, repeats // 2), device,
    )  # fmt: skip
    full = render(volume, tf, camera, views="all", heuristics=(), settings=settings, device=device)
    stages = {
        "render_reference": ms_ref_plain,
        "depth_heuristic": max(0.0, heur_ms["two_layer"]),
        "disparity": disp_ms,
        "warp": warp_ms,
        "cnn": cnn_ms,
        "full_render": full_ms,
    }
    synth_ms = stages["render_reference"] + stages["depth_heuristic"] + disp_ms + warp_ms
    # the pipeline end to end, as lfnet-synth runs it (its own stage timer)
    pipe = [synthesise(volume, tf, camera, settings=settings, device=device, warp_out=buf).timings
            for _ in range(repeats + 1)][1:]  # fmt: skip
    nominal = nominal_samples_per_ray(volume, camera, step)
    out.update(
        stages_ms=stages,
        heuristics_ms=heur_ms,
        pipeline_ms={k: statistics.median(t[k] for t in pipe) for k in pipe[0]},
        synthesis_ms=synth_ms,
        speedup_no_cnn=full_ms / synth_ms,
        speedup_with_cnn=full_ms / (synth_ms + cnn_ms) if cnn is not None else None,
        samples_per_ray_nominal=nominal,
        samples_per_ray_evaluated=res.samples,
        marcher_effective_msamples_per_s=n_rays_view * nominal / (ms_ref_plain * 1e3),
        lightfield_effective_msamples_per_s=camera.n_views * n_rays_view * nominal / (full_ms * 1e3),
        warp_ms=warp_ms,
        warp_alloc_ms=warp_alloc_ms,
        warp_kornia_ms=warp_kornia_ms,
        warp_plain_grid_sample_ms=warp_plain_ms,
        step_world=step,
        step_voxels=step / volume.unit_distance,
    )
    if device.type == "cpu":
        t_torch = median_ms(lambda: render(volume, tf, camera, views="reference", heuristics=(), settings=settings,
                                           backend="torch"), 1)  # fmt: skip
        out["torch_marcher_view_ms"] = t_torch
    if vtk:
        log(f"[{volume.name}] VTK (separate process) ...")
        v = run_vtk(scene_cfg, camera_cfg, step, repeats)
        if "error" in v:
            out["vtk_error"] = v["error"]
            log(f"  VTK unavailable: {v['error']}")
        else:
            p = psnr(full.rgb.cpu(), v["rgb"])
            out.update(
                vtk_version=v["version"],
                vtk_threads=v["threads"],
                vtk_view_ms=v["view_ms"],
                vtk_lightfield_ms=v["lightfield_ms"],
                vtk_psnr=float(p.mean()),
                vtk_psnr_min=float(p.min()),
                ratio_view_lfnet_over_vtk=ms_ref_plain / v["view_ms"],
                ratio_lightfield_lfnet_over_vtk=full_ms / v["lightfield_ms"],
                speedup_vs_vtk=v["lightfield_ms"] / synth_ms,
            )
    return out


def environment(device: torch.device) -> dict:
    import numba

    info = {
        "device": str(device) if device.type == "cpu" else torch.cuda.get_device_name(device),
        "threads": torch.get_num_threads(),
        "numba_threads": numba.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "python": platform.python_version(),
    }
    try:
        info["load_average"] = os.getloadavg()
    except OSError:
        info["load_average"] = None
    return info


def finite_or_none(x):
    return x if isinstance(x, int | float) and math.isfinite(x) else None
