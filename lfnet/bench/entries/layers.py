"""Benchmark of layered warping (issue 13): PSNR / SSIM against the full ray cast and time, per layer budget K.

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

from lfnet.config.hydra import compose
from lfnet.config.scene import build_camera, build_layering, build_settings, build_tf, build_volume
from lfnet.evaluation.provenance import environment
from lfnet.jsonio import write_json
from lfnet.metrics import lightfield_scores
from lfnet.render import render
from lfnet.synthesis.files import layer_count
from lfnet.synthesis.pipeline import time_synthesis
from lfnet.synthesis.timing import median_ms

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


def bench_scene(name, overrides, size, repeats, log=print) -> dict:
    cfg, volume, tf, cam, settings = _scene(overrides, size)
    layering = build_layering(cfg.layering)
    log(f"[{name}] full light field ...")
    full_ms = median_ms(lambda: render(volume, tf, cam, views="all", heuristics=(), settings=settings), repeats)
    truth = render(volume, tf, cam, views="all", heuristics=(), settings=settings).rgb
    out = {"overrides": overrides, "full_render_ms": full_ms, "points": []}
    for K in LAYERS:
        for recast in RECAST:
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
    for key, t in result["targets"].items():
        detail = json.dumps({k: v for k, v in t.items() if k not in ("goal", "met")}, default=str)
        lines.append(f"- **{key}** ({t['goal']}): {'met' if t['met'] else 'missed'} — {detail}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/bench_layers.json")
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    if args.threads:
        import numba

        torch.set_num_threads(args.threads)
        numba.set_num_threads(args.threads)
    t0 = time.perf_counter()
    result = {"command": "scripts/bench_layers.py", "size": args.size, "repeats": args.repeats,
              "threads": torch.get_num_threads(), "environment": environment(torch.device("cpu")),
              "scenes": {}}  # fmt: skip
    for name, overrides in SCENES.items():
        for bname, baseline in BASELINES.items():
            result["scenes"][f"{name}_{bname}"] = bench_scene(f"{name}_{bname}",
                                                              [*overrides, f"camera.baseline={baseline}"],
                                                              args.size, args.repeats)  # fmt: skip
    result["targets"] = targets(result)
    result["wall_s"] = time.perf_counter() - t0
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result, indent=2, default=str)
    out.with_suffix(".md").write_text(markdown(result) + "\n")
    print(markdown(result))
    print(f"wrote {out} ({result['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
