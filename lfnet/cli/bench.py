"""``lfnet-bench``: every stage timed side by side, with VTK on the same scenes; writes ``bench.json``."""

from __future__ import annotations

import json

import hydra.utils
import torch
from omegaconf import DictConfig, OmegaConf

from lfnet.bench import benchmark_scene, environment
from lfnet.cli._hydra import output_dir, run

__all__ = ["bench", "main"]


def bench(cfg: DictConfig) -> dict:
    """Run the benchmark described by ``cfg`` (``conf/bench.yaml``) and write ``bench.json``."""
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
            )
            (out / "bench.json").write_text(json.dumps(results, indent=2))  # nothing lost if interrupted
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
    (out / "bench.json").write_text(json.dumps(results, indent=2))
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
            f"{r.get('speedup_vs_vtk', float('nan')):.1f}x", f"{r.get('vtk_psnr', float('nan')):.1f}",
        ]))  # fmt: skip
    return "\n".join(rows)


def main() -> None:
    run(bench, "bench")


if __name__ == "__main__":
    main()
