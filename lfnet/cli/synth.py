"""``lfnet-synth``: synthesise one light field from one ray-cast view and write everything a user looks at.

Writes into the run folder (``out=DIR`` or Hydra's): ``views.png`` (grid), ``reference.png``,
``disparity.png``, ``quilt_qs{C}x{R}a{A}.png``, ``lightfield.npz``, ``views.gif``, ``timings.json``; with
``exact=true`` also ``groundtruth.png``, ``groundtruth.npz`` and ``metrics.json``.
"""

from __future__ import annotations

import json
import time

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from lfnet.cli._hydra import output_dir, run
from lfnet.images import colour_map, save_gif, save_png, to_uint8
from lfnet.lightfield import quilt, quilt_filename, views_to_grid_image
from lfnet.metrics import lightfield_scores
from lfnet.pipeline import synthesise
from lfnet.render import render
from lfnet.scene import build_camera, build_settings, build_tf, build_volume

__all__ = ["main", "synth"]


def _load_model(path: str | None, device):
    if not path:
        return None
    from lfnet.models import load_network

    return load_network(path, map_location=device)


def synth(cfg: DictConfig) -> dict:
    """Run the synthesis described by ``cfg`` (``conf/synth.yaml``) and write its outputs; returns a summary."""
    out = output_dir(cfg)
    device = torch.device(cfg.device)
    print(f"building the scene ({cfg.volume.get('path') or cfg.volume.phantom}) ...", flush=True)
    volume = build_volume(cfg.volume).to(device)
    tf = build_tf(cfg.tf, volume)
    camera = build_camera(cfg.camera)
    settings = build_settings(cfg.render)
    model = _load_model(cfg.get("checkpoint"), device)
    if model is not None and tuple(model.grid) != camera.grid:
        raise ValueError(f"the checkpoint's network is for a {model.grid} grid, the camera has {camera.grid}")

    # the first call compiles the CPU kernels; time a second, warm call as an interactive viewer would see
    # (which also reuses its output buffer for the warp)
    print("synthesising ...", flush=True)
    buf = None
    if device.type == "cpu":
        buf = torch.empty(1, camera.n_views, 3, camera.height, camera.width)
    t0 = time.perf_counter()
    res = synthesise(volume, tf, camera, heuristic=cfg.heuristic, model=model, settings=settings,
                     refine_steps=int(cfg.refine_steps), depth_path=cfg.depth_path, device=device,
                     warp_out=buf)  # fmt: skip
    first_ms = 1e3 * (time.perf_counter() - t0)
    res = synthesise(volume, tf, camera, heuristic=cfg.heuristic, model=model, settings=settings,
                     refine_steps=int(cfg.refine_steps), depth_path=cfg.depth_path, device=device,
                     warp_out=buf)  # fmt: skip
    lf = res.lightfield.cpu()
    grid = camera.grid

    save_png(views_to_grid_image(lf, grid, pad=2), out / "views.png")
    save_png(res.reference, out / "reference.png")
    save_png(colour_map(res.disparity[0]), out / "disparity.png")
    aspect = float(cfg.quilt_aspect) if cfg.get("quilt_aspect") else camera.width / camera.height
    q_cols, q_rows = camera.cols, camera.rows  # the quilt layout matches the grid: no resampling needed
    save_png(quilt(lf, grid, q_cols, q_rows), out / quilt_filename(q_cols, q_rows, aspect))
    if cfg.get("gif", True):
        save_gif(lf, grid, out / "views.gif")
    np.savez_compressed(
        out / "lightfield.npz",
        lightfield=np.stack([to_uint8(v) for v in lf]),  # [V, H, W, 3] uint8
        disparity=res.disparity.cpu().numpy().astype(np.float32),
        zbuffer=res.zbuffer.cpu().numpy().astype(np.float32),
        grid=np.array(grid),
        reference_index=np.array(camera.reference_index),
        camera=json.dumps(camera.to_dict()),
    )
    timings = dict(res.timings)
    timings["total"] = sum(res.timings.values())
    timings["first_call_ms"] = first_ms
    summary = {"out": str(out), "timings": timings, "depth_path": res.depth_path}

    if cfg.get("exact"):
        print(f"ray-casting all {camera.n_views} views for the ground truth ...", flush=True)
        render(volume, tf, camera, views="all", settings=settings, device=device)  # warm-up at full size
        t0 = time.perf_counter()
        truth = render(volume, tf, camera, views="all", settings=settings, device=device).rgb.cpu()
        timings["full_render"] = 1e3 * (time.perf_counter() - t0)
        save_png(views_to_grid_image(truth, grid, pad=2), out / "groundtruth.png")
        np.savez_compressed(out / "groundtruth.npz", lightfield=np.stack([to_uint8(v) for v in truth]))
        scores = lightfield_scores(lf, truth, camera.reference_view)
        metrics = {**scores, "speedup": timings["full_render"] / timings["total"],
                   "reference_view": camera.reference_view, "grid": list(grid)}  # fmt: skip
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        summary["metrics"] = {k: metrics[k]["mean"] for k in ("psnr", "ssim")} | {"speedup": metrics["speedup"]}

    (out / "timings.json").write_text(json.dumps(
        {**timings, "device": str(device), "depth_path": res.depth_path,
         "config": OmegaConf.to_container(cfg, resolve=True)}, indent=2))  # fmt: skip
    line = ", ".join(f"{k} {v:.1f} ms" for k, v in timings.items() if k != "first_call_ms")
    print(f"timings: {line}")
    if "metrics" in summary:
        m = summary["metrics"]
        print(f"vs ray-cast: PSNR {m['psnr']:.2f} dB, SSIM {m['ssim']:.4f}, speed-up {m['speedup']:.1f}x")
    print(f"wrote {out}")
    return summary


def main() -> None:
    run(synth, "synth")


if __name__ == "__main__":
    main()
