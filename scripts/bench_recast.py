"""Benchmark of selective exact re-casting (issue 10): PSNR / SSIM against the full ray cast and time, per budget.

On four scenes (256², 8×8, the lfnet-synth defaults): the head with its opaque skin, the heart, the head at 4× the
baseline, and the head with the semi-transparent ``head_mixed`` TF. For every budget (0, 0.5 %, 1 %, 2 %, 5 %,
10 %, 20 %, auto) the mask's synthesis is timed (median stage total of ``--repeats`` warm calls) and scored; the
oracle (the pixels with the largest true error re-cast) is scored at the same budgets with its own ray-cast time.
Ray-casting all views with lfnet, and VTK's full light field (``lfnet-bench``'s separate-process runner, when vtk is
installed), are timed in the same run. Also measures the per-ray cost of a ray subset against the full render.

    python scripts/bench_recast.py --out runs/bench_recast.json [--size 256] [--repeats 3] [--no-vtk]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from lfnet.config.hydra import compose
from lfnet.config.scene import build_camera, build_reliability, build_settings, build_tf, build_volume
from lfnet.evaluation.bench import run_vtk
from lfnet.evaluation.provenance import environment
from lfnet.jsonio import write_json
from lfnet.metrics import lightfield_scores
from lfnet.render import render, render_rays
from lfnet.synthesis.pipeline import time_synthesis
from lfnet.synthesis.recast import oracle_pixels, write_pixels
from lfnet.synthesis.timing import median_ms

BUDGETS = [0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, "auto"]
SCENES = {
    "head": [],
    "heart": ["volume=heart"],
    "head_4x_baseline": ["camera.baseline=0.024"],
    "head_mixed": ["tf.preset=head_mixed"],
}


def _scene(overrides, size):
    cfg = compose("synth", [*overrides, f"camera.width={size}", f"camera.height={size}"])
    volume = build_volume(cfg.volume)
    tf = build_tf(cfg.tf, volume)
    return cfg, volume, tf, build_camera(cfg.camera), build_settings(cfg.render), build_reliability(cfg.reliability)


def bench_scene(name, overrides, size, repeats, vtk, log=print) -> dict:
    cfg, volume, tf, cam, settings, rel = _scene(overrides, size)
    log(f"[{name}] full light field ...")
    full_ms = median_ms(lambda: render(volume, tf, cam, views="all", heuristics=(), settings=settings), repeats)
    truth = render(volume, tf, cam, views="all", heuristics=(), settings=settings).rgb
    ref = cam.reference_view
    out = {"overrides": overrides, "full_render_ms": full_ms, "points": []}
    warp_lf = None
    for b in BUDGETS:
        stages, res = time_synthesis(volume, tf, cam, repeats, settings=settings, recast=b, reliability=rel)
        s = lightfield_scores(res.lightfield.cpu(), truth, ref)
        row = {"budget": b, "method": "mask", "recast_fraction": res.recast_fraction, "time_ms": stages["total"],
               "stages_ms": stages, "psnr": s["psnr"]["mean"], "ssim": s["ssim"]["mean"],
               "speedup_vs_lfnet": full_ms / stages["total"]}  # fmt: skip
        out["points"].append(row)
        log(f"  mask {b}: {row['psnr']:.2f} dB, {row['time_ms']:.1f} ms, {100 * res.recast_fraction:.2f} %")
        if b == 0:
            warp_lf, warp_ms = res.lightfield.clone(), stages["total"]
    for b in [x for x in BUDGETS if x not in (0, "auto")]:
        flat = oracle_pixels(warp_lf, truth, b, ref)
        ms = median_ms(lambda flat=flat: render_rays(volume, tf, cam, flat, settings=settings), repeats)
        rays = render_rays(volume, tf, cam, flat, settings=settings)
        s = lightfield_scores(write_pixels(warp_lf.clone(), flat, rays.rgb), truth, ref)
        out["points"].append({"budget": b, "method": "oracle", "time_ms": warp_ms + ms, "psnr": s["psnr"]["mean"],
                              "ssim": s["ssim"]["mean"]})  # fmt: skip
        log(f"  oracle {b}: {s['psnr']['mean']:.2f} dB")
    # per-ray cost: a 5 % subset against the full render
    n = cam.n_views * cam.height * cam.width
    flat = torch.randperm(n, generator=torch.Generator().manual_seed(0))[: n // 20]
    sub_ms = median_ms(lambda: render_rays(volume, tf, cam, flat, settings=settings), repeats)
    out["per_ray_ns"] = {"full": 1e6 * full_ms / n, "subset_5pct_random": 1e6 * sub_ms / flat.numel()}
    out["per_ray_ratio"] = out["per_ray_ns"]["subset_5pct_random"] / out["per_ray_ns"]["full"]
    if vtk:
        log(f"[{name}] VTK (separate process) ...")
        scene_cfg = {"volume": dict(cfg.volume), "tf": dict(cfg.tf)}
        v = run_vtk(scene_cfg, dict(cfg.camera), settings.step or 0.5 * volume.unit_distance, 1)
        out["vtk_lightfield_ms"] = v.get("lightfield_ms")
        out["vtk_error"] = v.get("error")
    for p in out["points"]:
        if out.get("vtk_lightfield_ms"):
            p["speedup_vs_vtk"] = out["vtk_lightfield_ms"] / p["time_ms"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_recast.json"))
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-vtk", action="store_true")
    ap.add_argument("--scenes", nargs="*", default=list(SCENES))
    a = ap.parse_args()
    t0 = time.perf_counter()
    result = {"environment": environment(torch.device("cpu")), "size": a.size, "repeats": a.repeats, "scenes": {}}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    for name in a.scenes:
        result["scenes"][name] = bench_scene(name, SCENES[name], a.size, a.repeats, not a.no_vtk)
        write_json(a.out, result, indent=2, default=str)  # nothing lost if interrupted
    result["wall_s"] = time.perf_counter() - t0
    write_json(a.out, result, indent=2, default=str)
    print(table(result))
    print(f"wrote {a.out}")


def table(result) -> str:
    rows = ["| scene | budget | re-cast | PSNR mask | PSNR oracle | SSIM mask | ms | vs lfnet full | vs VTK full |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for name, sc in result["scenes"].items():
        oracle = {p["budget"]: p for p in sc["points"] if p["method"] == "oracle"}
        for p in (q for q in sc["points"] if q["method"] == "mask"):
            o = oracle.get(p["budget"])
            b = p["budget"] if p["budget"] == "auto" else f"{100 * p['budget']:g} %"
            vtk = f"{p['speedup_vs_vtk']:.1f}×" if p.get("speedup_vs_vtk") else "n/a"
            orc = f"{o['psnr']:.2f}" if o else "–"
            rows.append(f"| {name} | {b} | {100 * p['recast_fraction']:.2f} % | {p['psnr']:.2f} | {orc} | "
                        f"{p['ssim']:.4f} | {p['time_ms']:.1f} | {p['speedup_vs_lfnet']:.1f}× | {vtk} |")  # fmt: skip
        r = sc["per_ray_ns"]
        rows.append(f"| {name} | per ray | full {r['full']:.0f} ns, 5 % subset {r['subset_5pct_random']:.0f} ns "
                    f"({sc['per_ray_ratio']:.2f}×) | | | | | | |")  # fmt: skip
    return "\n".join(rows)


if __name__ == "__main__":
    main()
