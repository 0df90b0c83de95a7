"""``recast``: selective exact re-casting (issue 10): PSNR / SSIM against the full ray cast and time, per budget.

On four scenes (256², 8×8, the lfnet-synth defaults): the head with its opaque skin, the heart, the head at 4× the
baseline, and the head with the semi-transparent ``head_mixed`` TF. For every budget (0, 0.5 %, 1 %, 2 %, 5 %,
10 %, 20 %, auto) the mask's synthesis is timed (median stage total of ``--repeats`` warm calls) and scored; the
oracle (the pixels with the largest true error re-cast) is scored at the same budgets with its own ray-cast time.
Ray-casting all views with lfnet, and VTK's full light field (``lfnet-bench``'s separate-process runner, when vtk is
installed), are timed in the same run. Also measures the per-ray cost of a ray subset against the full render.

The cost model (issue 20), at the 5 % budget: the stage's sub-times (score, selection, ray set-up, marching; medians
of ``--repeats`` calls) and its work (rays, samples, brick checks), against the *same rays* inside the full render
(their share of its samples: their counts are identical, so ``per_ray_cost_ratio`` is pure overhead); the gather
score against the splat, the rays in screen tiles against view/row order, a random 5 % subset, and the layered
splat against the backward gather. ``mask`` points rank by the default score (the gather), ``mask_splat`` points by
the splat (the ranking before issue 20), ``mask_terms`` by the gather's terms alone (no relocation, no view
balance: the gather as it first landed); ``score_terms_ms`` times that score.

    python scripts/bench_recast.py --out runs/bench_recast.json [--size 256] [--repeats 3] [--no-vtk]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from lfnet.bench.record import figure, median_figure, target
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.bench.timing import time_call, time_interleaved
from lfnet.config.hydra import compose
from lfnet.config.scene import build_camera, build_reliability, build_settings, build_tf, build_volume
from lfnet.evaluation.bench import run_vtk
from lfnet.evaluation.provenance import environment
from lfnet.metrics import lightfield_scores
from lfnet.render import render, render_rays
from lfnet.render.layers import LayerSettings
from lfnet.synthesis.disparity import zbuffer_to_disparity
from lfnet.synthesis.layered_warp import layer_disparities, warp_layers
from lfnet.synthesis.pipeline import synthesise, time_synthesis
from lfnet.synthesis.recast import oracle_pixels, write_pixels
from lfnet.synthesis.reliability import reliability_score
from lfnet.synthesis.result import FRONT_HEURISTIC
from lfnet.synthesis.warp import warp_light_field

BUDGETS = [0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, "auto"]
#: the rankings compared with the default at 2, 5 and 10 %: the splat (before issue 20) and the gather's terms
#: alone (no relocation, no view balance: the gather as it first landed)
COMPARED = {
    "mask_splat": {"method": "splat"},
    "mask_terms": {"method": "gather", "relocation": 0.0, "view_balance": 0.0},
}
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


def median_ms(fn, repeats: int) -> float:
    return time_call(fn, repeats).median


def bench_scene(name, overrides, size, repeats, vtk, log=print, budgets=BUDGETS) -> dict:
    cfg, volume, tf, cam, settings, rel = _scene(overrides, size)
    log(f"[{name}] full light field ...")
    full_t = time_call(lambda: render(volume, tf, cam, views="all", heuristics=(), settings=settings), repeats)
    full_ms = full_t.median
    full = render(volume, tf, cam, views="all", heuristics=(), settings=settings)
    truth, work = full.rgb, full.work
    ref = cam.reference_view
    out = {"overrides": overrides, "full_render_ms": full_ms, "full_render_spread_ms": [full_t.min, full_t.max],
           "points": []}  # fmt: skip
    warp_lf = None
    for b in budgets:
        stages, res = time_synthesis(volume, tf, cam, repeats, settings=settings, recast=b, reliability=rel)
        s = lightfield_scores(res.lightfield.cpu(), truth, ref)
        row = {"budget": b, "method": "mask", "recast_fraction": res.recast_fraction, "time_ms": stages["total"],
               "stages_ms": stages, "psnr": s["psnr"]["mean"], "ssim": s["ssim"]["mean"],
               "speedup_vs_lfnet": full_ms / stages["total"]}  # fmt: skip
        out["points"].append(row)
        log(f"  mask {b}: {row['psnr']:.2f} dB, {row['time_ms']:.1f} ms, {100 * res.recast_fraction:.2f} %")
        if b == 0:
            warp_lf, warp_ms = res.lightfield.clone(), stages["total"]
        for method, variant in COMPARED.items():
            if b not in (0.02, 0.05, 0.1):
                continue
            other = dataclasses.replace(rel, **variant)
            st_s, res_s = time_synthesis(volume, tf, cam, 1, settings=settings, recast=b, reliability=other)
            sc = lightfield_scores(res_s.lightfield.cpu(), truth, ref)
            out["points"].append(
                {
                    "budget": b,
                    "method": method,
                    "recast_fraction": res_s.recast_fraction,
                    "time_ms": st_s["total"],
                    "psnr": sc["psnr"]["mean"],
                    "ssim": sc["ssim"]["mean"],
                    "speedup_vs_lfnet": full_ms / st_s["total"],
                }
            )
            log(f"  {method} {b}: {sc['psnr']['mean']:.2f} dB")
    for b in [x for x in budgets if x not in (0, "auto")]:
        flat = oracle_pixels(warp_lf, truth, b, ref)
        ms = median_ms(lambda flat=flat: render_rays(volume, tf, cam, flat, settings=settings), repeats)
        rays = render_rays(volume, tf, cam, flat, settings=settings)
        s = lightfield_scores(write_pixels(warp_lf.clone(), flat, rays.rgb), truth, ref)
        out["points"].append({"budget": b, "method": "oracle", "time_ms": warp_ms + ms, "psnr": s["psnr"]["mean"],
                              "ssim": s["ssim"]["mean"]})  # fmt: skip
        log(f"  oracle {b}: {_db(s['psnr']['mean'])} dB")
    out["cost_model"] = cost_model(volume, tf, cam, settings, rel, full_ms, work, repeats, log)
    out["shares"] = oracle_shares(out["points"])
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


def _interleaved(fns: dict, repeats: int) -> dict:
    """Median ms of each callable, the calls interleaved (one warm-up each) so that drift hits all alike."""
    return {k: t.median for k, t in time_interleaved(fns, max(3, repeats)).items()}


def cost_model(volume, tf, cam, settings, rel, full_ms, work, repeats, log=print, budget=0.05) -> dict:
    """The re-cast stage at ``budget`` as time and work, against the same rays inside the full render."""
    calls = [synthesise(volume, tf, cam, settings=settings, recast=budget, reliability=rel) for _ in range(repeats + 1)]
    res = calls[-1]
    med = {k: statistics.median(c.recast_cost[k] for c in calls[1:]) for k in
           ("score_ms", "select_ms", "prepare_ms", "setup_ms", "march_ms")}  # fmt: skip
    flat = res.recast_pixels.numpy()
    samples, bricks = work["samples"].astype(np.int64), work["bricks"].astype(np.int64)
    share = samples[flat].sum() / max(1, samples.sum())
    same_rays_ms = full_ms * share  # their share of the full render's work
    stages = calls[-1].timings
    # the score two ways, the warp it ranks and the selection, interleaved
    ref, disp = res.reference_render, res.disparity
    front = zbuffer_to_disparity(ref.depth[FRONT_HEURISTIC][0], cam).to(torch.float32)
    variants = {"gather": {"method": "gather"}, "splat": {"method": "splat"},
                "terms": COMPARED["mask_terms"]}  # fmt: skip
    score_of = {m: (lambda v=v: reliability_score(disp, cam.grid, front, ref.alpha[0],
                                                  dataclasses.replace(rel, **v), ref.rgb[0], warped=res.warped))
                for m, v in variants.items()}  # fmt: skip
    parts = _interleaved({
        "score_gather_ms": score_of["gather"], "score_splat_ms": score_of["splat"],
        "score_terms_ms": score_of["terms"],
        "warp_ms": lambda: warp_light_field(ref.rgb[0][None], disp[None], grid=cam.grid,
                                            ref_index=cam.reference_index),
        "march_rowmajor_ms": lambda: render_rays(volume, tf, cam, res.recast_pixels, settings=settings, tile=0),
        "march_tile8_ms": lambda: render_rays(volume, tf, cam, res.recast_pixels, settings=settings, tile=8),
    }, repeats)  # fmt: skip
    layered = _layered_warps(volume, tf, cam, settings, repeats)
    cm = {
        "budget": budget,
        **med,
        "rays": int(flat.size),
        "samples_per_ray": float(samples[flat].mean()) if flat.size else 0.0,
        "bricks_per_ray": float(bricks[flat].mean()) if flat.size else 0.0,
        "full_samples_per_ray": float(samples.mean()),
        "full_bricks_per_ray": float(bricks.mean()),
        "samples_ratio": float(samples[flat].mean() / max(samples.mean(), 1e-12)) if flat.size else 0.0,
        "same_rays_in_full_ms": same_rays_ms,
        "per_ray_cost_ratio": med["march_ms"] / max(same_rays_ms, 1e-12),
        "pro_rata_ms": full_ms * flat.size / samples.size,  # f × the full render: the floor if rays were average
        "stage_ms": dict(stages),
        "score_select_over_warp": (med["score_ms"] + med["select_ms"]) / max(stages["warp"], 1e-12),
        **parts,
        "layered": layered,
    }
    log(f"  cost model: score {med['score_ms']:.1f} ms, select {med['select_ms']:.1f} ms, march {med['march_ms']:.1f}"
        f" ms for {flat.size} rays of {cm['samples_per_ray']:.1f} samples (full render {samples.mean():.1f}); "
        f"per-ray cost ratio {cm['per_ray_cost_ratio']:.2f}")  # fmt: skip
    return cm


def _layered_warps(volume, tf, cam, settings, repeats) -> dict:
    """The layered warp (K = 2) by its forward splat against its backward gather, and the plain warp."""
    ls = LayerSettings(max_layers=2)
    cast = render(volume, tf, cam, views="reference", heuristics=("two_layer",), settings=settings, layers=ls)
    zb = cast.depth["two_layer"][0]
    disp = zbuffer_to_disparity(zb, cam).to(torch.float32)
    ld, span = layer_disparities(cast.layers, disp, cam)
    bg = settings.background
    fns = {f"layered_{m}_ms": (lambda m=m: warp_layers(cast.layers, ld, cam.grid, cam.reference_index, 0, bg,
                                                       method=m, span=span))
           for m in ("splat", "backward")}  # fmt: skip
    fns["plain_warp_ms"] = lambda: warp_light_field(cast.rgb[0][None], disp[None], grid=cam.grid,
                                                    ref_index=cam.reference_index)  # fmt: skip
    t = _interleaved(fns, repeats)
    t["splat_over_backward"] = t["layered_splat_ms"] / max(t["layered_backward_ms"], 1e-12)
    return t


def _db(x) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def oracle_shares(points) -> dict:
    """Share (%) of the oracle's gain in dB that each ranking reaches, per budget."""
    base = next(p["psnr"] for p in points if p["method"] == "mask" and p["budget"] == 0)
    # (an oracle that leaves no error has PSNR null: no share to take of it)
    oracle = {p["budget"]: p["psnr"] for p in points if p["method"] == "oracle" and p["psnr"] is not None}
    out = {}
    for p in points:
        if p["method"] in ("mask", *COMPARED) and p["budget"] in oracle and oracle[p["budget"]] > base:
            out.setdefault(p["method"], {})[str(p["budget"])] = 100 * (p["psnr"] - base) / (oracle[p["budget"]] - base)
    return out


#: issue 10's targets (docs/benchmarks.md): PSNR at recast=0.05, and the opaque scenes' share of the oracle's gain
QUALITY_AT_5 = {"head": 45.0, "heart": 38.0, "head_4x_baseline": 34.0}
OPAQUE = ("head", "heart", "head_4x_baseline")


def _figures(result: dict) -> tuple[dict, list]:
    figs, targets = {}, []
    for name, sc in result["scenes"].items():
        figs[f"{name}/full_render_ms"] = figure(sc["full_render_ms"], "ms", bounds=sc["full_render_spread_ms"])
        for p in sc["points"]:
            b = p["budget"] if p["budget"] == "auto" else f"{100 * p['budget']:g}%"
            key = f"{name}/{p['method']}/{b}"
            figs[f"{key}/psnr"] = figure(p["psnr"], "dB", reason="identical to the exact light field")
            figs[f"{key}/time_ms"] = median_figure(p["time_ms"], "ms")
        figs[f"{name}/per_ray_ratio"] = figure(sc["per_ray_ratio"], "x")
        figs[f"{name}/cost_model/per_ray_cost_ratio"] = figure(sc["cost_model"]["per_ray_cost_ratio"], "x")
        for b in ("0.02", "0.05"):
            share = sc["shares"].get("mask", {}).get(b)
            if share is not None:
                key = f"{name}/mask_share_of_oracle_gain/{100 * float(b):g}%"
                figs[key] = figure(share, "%")
                if name in OPAQUE:
                    targets.append(target(figs, key, ">=", 70.0))
        at5 = next((p for p in sc["points"] if p["method"] == "mask" and p["budget"] == 0.05), None)
        if at5 is not None:
            figs[f"{name}/mask/5%/speedup_vs_lfnet"] = figure(at5["speedup_vs_lfnet"], "x")
            targets.append(target(figs, f"{name}/mask/5%/speedup_vs_lfnet", ">=", 8.0))
            if at5.get("speedup_vs_vtk"):
                figs[f"{name}/mask/5%/speedup_vs_vtk"] = figure(at5["speedup_vs_vtk"], "x")
                targets.append(target(figs, f"{name}/mask/5%/speedup_vs_vtk", ">=", 15.0))
            if name in QUALITY_AT_5:
                targets.append(target(figs, f"{name}/mask/5%/psnr", ">=", QUALITY_AT_5[name]))
    return figs, targets


def measure(params: dict, log=print) -> Measured:
    t0 = time.perf_counter()
    size, repeats = params["size"], params["repeats"]
    result = {"environment": environment(torch.device("cpu")), "size": size, "repeats": repeats, "scenes": {}}
    for name in params["scenes"]:
        result["scenes"][name] = bench_scene(name, SCENES[name], size, repeats, params["vtk"], log, params["budgets"])
    result["wall_s"] = time.perf_counter() - t0
    log(table(result))
    return Measured(result, *_figures(result))


FULL = {"size": 256, "repeats": 3, "vtk": True, "scenes": list(SCENES), "budgets": BUDGETS}

BENCHMARK = Benchmark(
    name="recast",
    purpose="selective exact re-casting: PSNR/SSIM and time per budget, the mask against the oracle; its cost model",
    sweeps="head, heart, head at 4× baseline, head_mixed; 256² 8×8; budgets 0–20 % and auto; VTK's full light field",
    measure=measure,
    full=FULL,
    smoke={**FULL, "size": 24, "repeats": 1, "vtk": False, "scenes": ["head"], "budgets": [0, 0.05]},
    tables=lambda record: {"points": table(record)},
    script="scripts/bench_recast.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_recast.json"))
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-vtk", action="store_true")
    ap.add_argument("--scenes", nargs="*", default=list(SCENES))
    a = ap.parse_args(argv)
    run_to_file(BENCHMARK, {"size": a.size, "repeats": a.repeats, "vtk": not a.no_vtk, "scenes": a.scenes}, a.out)


def table(result) -> str:
    rows = ["| scene | budget | re-cast | PSNR mask | PSNR oracle | SSIM mask | ms | vs lfnet full | vs VTK full |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for name, sc in result["scenes"].items():
        oracle = {p["budget"]: p for p in sc["points"] if p["method"] == "oracle"}
        for p in (q for q in sc["points"] if q["method"] in ("mask", *COMPARED)):
            o = oracle.get(p["budget"]) if p["method"] == "mask" else None
            b = p["budget"] if p["budget"] == "auto" else f"{100 * p['budget']:g} %"
            vtk = f"{p['speedup_vs_vtk']:.1f}×" if p.get("speedup_vs_vtk") else "n/a"
            orc = _db(o["psnr"]) if o else "–"
            b = b if p["method"] == "mask" else f"{b} ({p['method'][5:]})"
            rows.append(f"| {name} | {b} | {100 * p['recast_fraction']:.2f} % | {p['psnr']:.2f} | {orc} | "
                        f"{p['ssim']:.4f} | {p['time_ms']:.1f} | {p['speedup_vs_lfnet']:.1f}× | {vtk} |")  # fmt: skip
        r = sc["per_ray_ns"]
        rows.append(f"| {name} | per ray | full {r['full']:.0f} ns, 5 % subset {r['subset_5pct_random']:.0f} ns "
                    f"({sc['per_ray_ratio']:.2f}×) | | | | | | |")  # fmt: skip
    head = ("| scene | score ms (terms alone / splat) | select ms | warp ms | (score + select) / warp | rays | "
            "samples/ray (full render) | march ms | same rays in the full render | per-ray cost ratio | "
            "rows / 8 px tiles ms | layered splat / backward |")  # fmt: skip
    rows += ["", head, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, sc in result["scenes"].items():
        c = sc["cost_model"]
        rows.append(f"| {name} | {c['score_ms']:.1f} ({c.get('score_terms_ms', float('nan')):.1f} / "
                    f"{c['score_splat_ms']:.1f}) | {c['select_ms']:.1f} | "
                    f"{c['stage_ms']['warp']:.1f} | {c['score_select_over_warp']:.2f} | {c['rays']} | "
                    f"{c['samples_per_ray']:.1f} ({c['full_samples_per_ray']:.1f}) | {c['march_ms']:.1f} | "
                    f"{c['same_rays_in_full_ms']:.1f} | {c['per_ray_cost_ratio']:.2f} | {c['march_rowmajor_ms']:.0f} / "
                    f"{c['march_tile8_ms']:.0f} | {c['layered']['splat_over_backward']:.2f} |")  # fmt: skip
    return "\n".join(rows)


if __name__ == "__main__":
    main()
