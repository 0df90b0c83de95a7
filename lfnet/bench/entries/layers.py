"""``layers``: layered warping (issue 13): PSNR / SSIM against the full ray cast and time, per layer budget K.

Scenes (256², 8×8, the lfnet-synth defaults otherwise): the head with the semi-transparent ``head_mixed`` TF and
with the opaque ``head_skin`` TF, and the heart, each at 1× and 4× the default baseline. For K = 1 (single-depth
synthesis), 2, 4, 8 — each without and with re-casting 5 % of the pixels — the synthesis is timed (median stage
total of ``--repeats`` warm calls, :func:`lfnet.synthesis.pipeline.time_synthesis`) and scored against every view
ray-cast with the same settings; ray-casting all views is timed in the same run. Also records the layers the rays
kept and, for K = 4, the cost of going on behind early termination (``transmittance_floor``) and of the
``backward`` layer warp.

    python scripts/bench_layers.py --out runs/bench_layers.json [--size 256] [--repeats 3] [--threads N]

``--threads`` sets torch's and numba's thread counts (default: as they are); on a machine shared with another job,
one thread per process keeps the thread pools from waiting on each other (each torch call then costs what it
costs, not a scheduler round).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import torch

from lfnet.bench.record import figure, median_figure, target
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.bench.timing import time_call
from lfnet.config.hydra import compose
from lfnet.config.scene import build_camera, build_layering, build_settings, build_tf, build_volume
from lfnet.evaluation.provenance import environment
from lfnet.metrics import lightfield_scores
from lfnet.render import render
from lfnet.synthesis.files import layer_count
from lfnet.synthesis.pipeline import time_synthesis

LAYERS = [1, 2, 4, 8]
RECAST = [0, 0.05]
SCENES = {
    "head_mixed": ["tf.preset=head_mixed"],
    "head_skin": ["tf.preset=head_skin"],
    "heart": ["volume=heart"],
}
BASELINES = {"1x": 0.006, "4x": 0.024}


def _scene(overrides, size):
    cfg = compose("synth", [*overrides, f"camera.width={size}", f"camera.height={size}"])
    volume = build_volume(cfg.volume)
    return cfg, volume, build_tf(cfg.tf, volume), build_camera(cfg.camera), build_settings(cfg.render)


def _point(volume, tf, cam, settings, truth, repeats, full_ms, **kwargs) -> tuple[dict, object]:
    stages, res = time_synthesis(volume, tf, cam, repeats, settings=settings, **kwargs)
    s = lightfield_scores(res.lightfield.cpu(), truth, cam.reference_view)
    row = {"time_ms": stages["total"], "stages_ms": stages, "psnr": s["psnr"]["mean"], "ssim": s["ssim"]["mean"],
           "recast_fraction": res.recast_fraction, "layer_count": layer_count(res),
           "speedup_vs_full_render": full_ms / stages["total"]}  # fmt: skip
    return row, res


def bench_scene(name, overrides, size, repeats, log=print, layers=LAYERS, recasts=RECAST) -> dict:
    cfg, volume, tf, cam, settings = _scene(overrides, size)
    layering = build_layering(cfg.layering)
    log(f"[{name}] full light field ...")
    full = time_call(lambda: render(volume, tf, cam, views="all", heuristics=(), settings=settings), repeats)
    full_ms = full.median
    truth = render(volume, tf, cam, views="all", heuristics=(), settings=settings).rgb
    out = {"overrides": overrides, "full_render_ms": full_ms, "full_render_spread_ms": [full.min, full.max],
           "points": []}  # fmt: skip
    for K in layers:
        for recast in recasts:
            row, _ = _point(volume, tf, cam, settings, truth, repeats, full_ms, layers=K, recast=recast,
                            layering=layering)  # fmt: skip
            out["points"].append({"layers": K, "recast": recast, **row})
            log(f"  K={K} recast={recast}: {row['psnr']:.2f} dB, SSIM {row['ssim']:.4f}, {row['time_ms']:.0f} ms "
                f"(warp {row['stages_ms']['warp']:.0f}, layers {row['stages_ms']['layers']:.0f}), "
                f"mean {row['layer_count']['mean']:.2f} layers/ray")  # fmt: skip
    variants = {"floor_1e-3": replace(layering, transmittance_floor=1e-3),
                "backward": replace(layering, warp="backward")}  # fmt: skip
    for label, lay in variants.items():
        row, _ = _point(volume, tf, cam, settings, truth, repeats, full_ms, layers=4, layering=lay)
        out["points"].append({"layers": 4, "recast": 0, "variant": label, **row})
        log(f"  K=4 {label}: {row['psnr']:.2f} dB, {row['time_ms']:.0f} ms")
    return out


def _single(points, recast=0):
    return next(p for p in points if p["layers"] == 1 and p["recast"] == recast and "variant" not in p)


def targets(result: dict) -> dict:
    """The issue's targets, each with the measured numbers and whether it is met."""
    sc = result["scenes"]
    out = {}
    for base, goal in (("1x", 36.0), ("4x", 32.0)):
        if f"head_mixed_{base}" not in sc:
            continue
        pts = sc[f"head_mixed_{base}"]["points"]
        single = _single(pts)
        within = [p for p in pts if p["recast"] == 0 and "variant" not in p and p["layers"] > 1
                  and p["time_ms"] <= 3 * single["time_ms"]]  # fmt: skip
        best = max(within, key=lambda p: p["psnr"], default=None)
        out[f"head_mixed_{base}"] = {
            "goal": f">= {goal} dB at <= 3x the single-depth time",
            "single": {"psnr": single["psnr"], "time_ms": single["time_ms"]},
            "best_within_3x": None if best is None else {k: best[k] for k in ("layers", "psnr", "time_ms")},
            "met": best is not None and best["psnr"] >= goal,
        }
    for name in ("head_skin_1x", "head_skin_4x", "heart_1x", "heart_4x"):
        if name not in sc:
            continue
        pts = sc[name]["points"]
        single = _single(pts)
        t1 = single["time_ms"]
        rows = [p for p in pts if p["recast"] == 0 and "variant" not in p and p["layers"] > 1]
        out[f"{name}_opaque"] = {
            "goal": ">= single-depth - 0.1 dB at <= 1.3x the time, every K",
            "rows": [
                {"layers": p["layers"], "dpsnr": p["psnr"] - single["psnr"], "time_ratio": p["time_ms"] / t1}
                for p in rows
            ],
            "met": all(p["psnr"] >= single["psnr"] - 0.1 and p["time_ms"] <= 1.3 * single["time_ms"] for p in rows),
        }
    for name, s in sc.items():
        pts = [p for p in s["points"] if "variant" not in p]
        best = max(pts, key=lambda p: p["psnr"])
        layered = [p for p in pts if p["layers"] > 1 and p["recast"] == 0.05]
        if not layered:
            continue
        top = max(layered, key=lambda p: p["psnr"])
        out[f"{name}_layers_plus_recast"] = {
            "goal": "layers + re-casting 5 %: the best point, >= 8x faster than ray-casting all views",
            "best": {k: best[k] for k in ("layers", "recast", "psnr")},
            "layers_recast": {k: top[k] for k in ("layers", "psnr", "speedup_vs_full_render")},
            "met": top["psnr"] >= best["psnr"] - 1e-9 and top["speedup_vs_full_render"] >= 8.0,
        }
    return out


def markdown(result: dict) -> str:
    lines = ["| scene | K | re-cast | PSNR (dB) | SSIM | time (ms) | warp (ms) | layers (ms) | layers/ray | "
             "× faster than ray-casting all |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for name, s in result["scenes"].items():
        for p in s["points"]:
            k = f"{p['layers']}" + (f" ({p['variant']})" if "variant" in p else "")
            lines.append(f"| {name} | {k} | {100 * p['recast']:g} % | {p['psnr']:.2f} | {p['ssim']:.4f} | "
                         f"{p['time_ms']:.0f} | {p['stages_ms']['warp']:.0f} | {p['stages_ms']['layers']:.0f} | "
                         f"{p['layer_count']['mean']:.2f} | {p['speedup_vs_full_render']:.1f} |")  # fmt: skip
        lines.append(f"| {name} | all views ray-cast | | | | {s['full_render_ms']:.0f} | | | | 1.0 |")
    lines.append("")
    old = result.get("targets_detail", result["targets"])  # a record holds them under targets_detail
    for key, t in old.items():
        detail = json.dumps({k: v for k, v in t.items() if k not in ("goal", "met")}, default=str)
        lines.append(f"- **{key}** ({t['goal']}): {'met' if t['met'] else 'missed'} — {detail}")
    return "\n".join(lines)


def _figures(result: dict) -> tuple[dict, list]:
    """The record's figures (every point's PSNR, SSIM and time) and the issue's targets as envelope targets."""
    figs = {}
    for name, sc in result["scenes"].items():
        figs[f"{name}/full_render_ms"] = figure(sc["full_render_ms"], "ms", bounds=sc["full_render_spread_ms"])
        for p in sc["points"]:
            key = f"{name}/K{p['layers']}/recast{100 * p['recast']:g}%" + (f"/{p['variant']}" if "variant" in p else "")
            figs[f"{key}/psnr"] = figure(p["psnr"], "dB")
            figs[f"{key}/ssim"] = figure(p["ssim"], "")
            figs[f"{key}/time_ms"] = median_figure(p["time_ms"], "ms")
    targets = []
    for key, t in result["targets"].items():
        if "best_within_3x" in t:
            best = t["best_within_3x"]
            figs[f"{key}/best_psnr_within_3x"] = figure(best and best["psnr"], "dB", reason="no layered point")
            targets.append(target(figs, f"{key}/best_psnr_within_3x", ">=", float(t["goal"].split()[1])))
        elif "rows" in t:
            figs[f"{key}/worst_dpsnr"] = figure(min(r["dpsnr"] for r in t["rows"]), "dB")
            figs[f"{key}/worst_time_ratio"] = figure(max(r["time_ratio"] for r in t["rows"]), "x")
            targets += [target(figs, f"{key}/worst_dpsnr", ">=", -0.1),
                        target(figs, f"{key}/worst_time_ratio", "<=", 1.3)]  # fmt: skip
        else:
            figs[f"{key}/speedup"] = figure(t["layers_recast"]["speedup_vs_full_render"], "x")
            figs[f"{key}/psnr_below_best"] = figure(t["best"]["psnr"] - t["layers_recast"]["psnr"], "dB")
            targets += [target(figs, f"{key}/speedup", ">=", 8.0),
                        target(figs, f"{key}/psnr_below_best", "<=", 1e-9)]  # fmt: skip
    return figs, targets


def measure(params: dict, log=print) -> Measured:
    if params["threads"]:
        import numba

        torch.set_num_threads(params["threads"])
        numba.set_num_threads(params["threads"])
    t0 = time.perf_counter()
    size, repeats = params["size"], params["repeats"]
    result = {"command": "scripts/bench_layers.py", "size": size, "repeats": repeats,
              "threads": torch.get_num_threads(), "environment": environment(torch.device("cpu")),
              "scenes": {}}  # fmt: skip
    for name in params["scenes"]:
        for bname in params["baselines"]:
            overrides = [*SCENES[name], f"camera.baseline={BASELINES[bname]}"]
            result["scenes"][f"{name}_{bname}"] = bench_scene(f"{name}_{bname}", overrides, size, repeats, log,
                                                              params["layers"], params["recast"])  # fmt: skip
    result["targets"] = targets(result)
    result["wall_s"] = time.perf_counter() - t0
    log(markdown(result))
    return Measured(result, *_figures(result))


FULL = {"size": 256, "repeats": 3, "threads": None, "scenes": list(SCENES), "baselines": list(BASELINES),
        "layers": LAYERS, "recast": RECAST}  # fmt: skip

BENCHMARK = Benchmark(
    name="layers",
    purpose="layered warping: PSNR/SSIM against ray-casting every view, and time, per layer budget K",
    sweeps="head (head_mixed, head_skin) and heart, 256² 8×8, baselines 1× and 4×, K = 1, 2, 4, 8, re-cast 0 / 5 %",
    measure=measure,
    full=FULL,
    smoke={**FULL, "size": 24, "repeats": 1, "scenes": ["head_mixed"], "baselines": ["1x"], "layers": [1, 2]},
    tables=lambda record: {"points": markdown(record)},
    script="scripts/bench_layers.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/bench_layers.json")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args(argv)
    rec = run_to_file(BENCHMARK, {"size": args.size, "repeats": args.repeats, "threads": args.threads}, args.out)
    Path(args.out).with_suffix(".md").write_text(markdown(rec) + "\n")
