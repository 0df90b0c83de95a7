"""``references``: several reference views (issue 19): PSNR / SSIM / ST-LPIPS against ray-casting every view, and
the time per stage, per reference count.

Scenes (the lfnet-synth defaults otherwise, lit as lfnet-synth lights them):

* ``ct_lkg``: the InVesalius head CT with ``display=lkg_portrait`` (48 views over a 40° cone; skipped with the
  reason when the Debian package is absent), at ``--lkg-scale`` of the device's view size;
* ``head_4x``: the 8×8 head at 4× the default baseline, ``--size``²;
* ``head_1x``: the default 8×8 head, ``--size``².

For each: ``references`` 1, N (a few counts) and ``auto``, each without and with ``recast=auto``; layers alone
(K = 4) and re-casting alone at about the time of the best reference point (the comparison at equal time). Each
point is the median stage total of ``--repeats`` warm calls (:func:`lfnet.synthesis.pipeline.time_synthesis`);
ray-casting every view is timed in the same run, by lfnet, with the same settings.

    python scripts/bench_references.py --out runs/bench_references.json [--size 256] [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from lfnet.bench.record import figure, median_figure, target
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.bench.timing import time_call
from lfnet.config.hydra import compose
from lfnet.config.scene import build_camera, build_settings, build_tf, build_volume
from lfnet.display.looking_glass import display_camera
from lfnet.evaluation.provenance import environment
from lfnet.metrics import STLPIPS_MIN_SIZE, StLpipsMetric, lightfield_scores
from lfnet.render import render
from lfnet.synthesis.pipeline import time_synthesis

CT = "/usr/share/doc/invesalius-examples/examples/Cranium.inv3"
TARGETS = {
    "ct_lkg": {"psnr": 35.0, "ssim": 0.95, "speedup": 6.0},
    "head_4x": {"psnr": 38.0, "speedup": 5.0},
}


def _scene(name: str, size: int, lkg_scale: float):
    if name == "ct_lkg":
        if not Path(CT).is_file():
            return None, f"{CT} is absent (apt-get install invesalius-examples)"
        cfg = compose("synth", [f"volume.path={CT}", "display=lkg_portrait"])
        cam = display_camera("lkg_portrait", cfg)
        cam = cam.with_(width=int(round(cam.width * lkg_scale)), height=int(round(cam.height * lkg_scale)))
    else:
        cfg = compose("synth", [f"camera.width={size}", f"camera.height={size}"])
        cam = build_camera(cfg.camera)
        if name == "head_4x":
            cam = cam.with_(baseline=4 * cam.baseline)
    volume = build_volume(cfg.volume)
    return (volume, build_tf(cfg.tf, volume), cam, build_settings(cfg.render)), None


class _Scorer:
    def __init__(self, truth: torch.Tensor, reference_view: int, stlpips: StLpipsMetric) -> None:
        self.truth, self.ref, self.metric = truth, reference_view, stlpips
        ok = stlpips.available and min(truth.shape[-2:]) >= STLPIPS_MIN_SIZE
        self.features = stlpips.reference(truth) if ok else None
        self.note = None if ok else (stlpips.reason or f"views under {STLPIPS_MIN_SIZE}² px")

    def __call__(self, lf: torch.Tensor) -> dict:
        s = lightfield_scores(lf, self.truth, self.ref)
        out = {"psnr": s["psnr"]["mean"], "ssim": s["ssim"]["mean"], "st_lpips": None}
        if self.features is not None:
            d = self.metric(lf, b_features=self.features)
            keep = [v for v in range(lf.shape[0]) if v != self.ref]
            out["st_lpips"] = float(d[keep].mean())
        return out


def _point(scene, score, full_ms, repeats, **options) -> dict:
    volume, tf, cam, settings = scene
    stages, res = time_synthesis(volume, tf, cam, repeats, settings=settings, **options)
    used = {k: res.references.get(k) for k in ("count", "views", "layout", "rule", "ms")}
    return {
        **options,
        **score(res.lightfield.cpu()),
        "time_ms": stages["total"],
        "stages_ms": stages,
        "speedup": full_ms / stages["total"],
        "recast_fraction": res.recast_fraction,
        "references_used": used,
    }


def _equal_time_recast(scene, score, full_ms, repeats, budget_ms, log) -> dict | None:
    """Re-casting alone (one reference) at about ``budget_ms``: the fraction found by two probes (re-cast time is
    close to linear in the fraction)."""
    lo = _point(scene, score, full_ms, 1, recast=0.01)
    per_pct = max(1e-3, lo["stages_ms"]["recast"])  # ms per 1 %
    frac = min(1.0, max(0.001, 0.01 * (budget_ms - (lo["time_ms"] - lo["stages_ms"]["recast"])) / per_pct))
    row = _point(scene, score, full_ms, repeats, recast=round(frac, 4))
    log(f"  recast alone at {row['recast']:.4f}: {row['psnr']:.2f} dB in {row['time_ms']:.0f} ms")
    return row


def bench_scene(name, size, repeats, counts, lkg_scale, stlpips, log=print) -> dict:
    scene, why = _scene(name, size, lkg_scale)
    if scene is None:
        log(f"[{name}] skipped: {why}")
        return {"skipped": why}
    volume, tf, cam, settings = scene
    log(f"[{name}] {cam.n_views} views of {cam.width}x{cam.height}: ray-casting all ...")
    full_t = time_call(lambda: render(volume, tf, cam, views="all", heuristics=(), settings=settings),
                       max(1, repeats - 1))  # fmt: skip
    full_ms = full_t.median
    truth = render(volume, tf, cam, views="all", heuristics=(), settings=settings).rgb.cpu()
    score = _Scorer(truth, cam.reference_view, stlpips)
    out = {"views": cam.n_views, "size": [cam.width, cam.height], "full_render_ms": full_ms,
           "full_render_spread_ms": [full_t.min, full_t.max], "points": [], "st_lpips_note": score.note}  # fmt: skip
    for refs in [1, *counts, "auto"]:
        for recast in (0, "auto"):
            row = _point(scene, score, full_ms, repeats, references=refs, recast=recast)
            out["points"].append(row)
            log(
                f"  references={refs} recast={recast}: {row['psnr']:.2f} dB, SSIM {row['ssim']:.4f}, "
                f"{row['time_ms']:.0f} ms ({row['speedup']:.1f}x; {row['references_used']['count']} refs)"
            )
    row = _point(scene, score, full_ms, repeats, layers=4)
    out["points"].append(row)
    log(f"  layers=4: {row['psnr']:.2f} dB in {row['time_ms']:.0f} ms")
    best = max((p for p in out["points"] if p.get("references", 1) != 1), key=lambda p: p["psnr"])
    out["equal_time"] = {"references": {k: best[k] for k in ("references", "recast", "psnr", "ssim", "time_ms")}}
    eq = _equal_time_recast(scene, score, full_ms, repeats, best["time_ms"], log)
    out["points"].append({**eq, "equal_time": True})
    out["equal_time"]["recast_alone"] = {k: eq[k] for k in ("recast", "psnr", "ssim", "time_ms")}
    return out


def targets(result: dict) -> dict:
    """The issue's targets with the measured numbers, met or missed."""
    out = {}
    for name, goal in TARGETS.items():
        if name not in result["scenes"]:
            continue
        sc = result["scenes"][name]
        if "points" not in sc:
            out[name] = {"goal": goal, "met": None, "why": sc.get("skipped")}
            continue
        ok = [p for p in sc["points"] if p["speedup"] >= goal["speedup"]]
        best = max(ok, key=lambda p: p["psnr"], default=None)
        met = best is not None and best["psnr"] >= goal["psnr"] and best["ssim"] >= goal.get("ssim", 0.0)
        keys = ("references", "recast", "layers", "psnr", "ssim", "speedup")
        out[name] = {"goal": goal, "best_at_speedup": None if best is None else {k: best.get(k) for k in keys},
                     "best_overall": {k: max(sc["points"], key=lambda p: p["psnr"]).get(k) for k in keys},
                     "met": met}  # fmt: skip
    sc = result["scenes"].get("head_1x", {})
    if "points" in sc and any(p.get("references") == "auto" for p in sc["points"]):
        one = next(p for p in sc["points"] if p.get("references") == 1 and p.get("recast") == 0)
        auto = next(p for p in sc["points"] if p.get("references") == "auto" and p.get("recast") == 0)
        out["head_1x_auto"] = {"goal": "auto loses nothing against references=1",
                               "references_1": {k: one[k] for k in ("psnr", "time_ms")},
                               "auto": {k: auto[k] for k in ("psnr", "time_ms")},
                               "auto_count": auto["references_used"]["count"],
                               "met": auto["psnr"] >= one["psnr"] - 1e-6}  # fmt: skip
    return out


def markdown(result: dict) -> str:
    lines = ["| scene | references | re-cast | layers | PSNR (dB) | SSIM | ST-LPIPS | ms | × faster | cast | "
             "warp+blend | re-cast (px %) |", "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for name, s in result["scenes"].items():
        for p in s.get("points", []):
            st, n = p["stages_ms"], p["references_used"]["count"]
            lp = "–" if p["st_lpips"] is None else f"{p['st_lpips']:.4f}"
            refs = f"{p.get('references', 1)}" + (f" → {n}" if p.get("references") == "auto" else "")
            lines.append(f"| {name} | {refs} | {p.get('recast', 0)} | {p.get('layers', 1)} | {p['psnr']:.2f} | "
                         f"{p['ssim']:.4f} | {lp} | {p['time_ms']:.0f} | {p['speedup']:.1f} | "
                         f"{st['render_reference'] + st['depth_heuristic'] + st['layers']:.0f} | {st['warp']:.0f} | "
                         f"{st['recast']:.0f} ({100 * p['recast_fraction']:.1f}) |")  # fmt: skip
    return "\n".join(lines)


def _figures(result: dict) -> tuple[dict, list]:
    figs, targets = {}, []
    for name, sc in result["scenes"].items():
        if "points" not in sc:
            figs[f"{name}/full_render_ms"] = figure(None, "ms", reason=sc.get("skipped"))
            continue
        figs[f"{name}/full_render_ms"] = figure(sc["full_render_ms"], "ms", bounds=sc["full_render_spread_ms"])
        for p in sc["points"]:
            key = (f"{name}/refs{p.get('references', 1)}/recast{p.get('recast', 0)}/layers{p.get('layers', 1)}"
                   + ("/equal_time" if p.get("equal_time") else ""))  # fmt: skip
            figs[f"{key}/psnr"] = figure(p["psnr"], "dB")
            figs[f"{key}/ssim"] = figure(p["ssim"], "")
            figs[f"{key}/time_ms"] = median_figure(p["time_ms"], "ms")
    for name, t in result["targets"].items():
        if name == "head_1x_auto":
            figs["head_1x/auto_minus_refs1_psnr"] = figure(t["auto"]["psnr"] - t["references_1"]["psnr"], "dB")
            targets.append(target(figs, "head_1x/auto_minus_refs1_psnr", ">=", -1e-6))
            continue
        goal, best = t["goal"], t.get("best_at_speedup")
        why = t.get("why") or f"no point at >= {goal['speedup']:g}x"
        for k, unit in (("psnr", "dB"), ("ssim", "")):
            if k in goal:
                key = f"{name}/best_{k}_at_{goal['speedup']:g}x"
                figs[key] = figure(best and best[k], unit, reason=why)
                targets.append(target(figs, key, ">=", goal[k]))
    return figs, targets


COUNTS = {"ct_lkg": [4, 6, 8, 12], "head_4x": [4, 6, 9], "head_1x": [4]}


def measure(params: dict, log=print) -> Measured:
    quick = params["quick"]
    size, repeats, scale = (64, 1, 0.15) if quick else (params["size"], params["repeats"], params["lkg_scale"])
    stlpips = StLpipsMetric.create("cpu")
    t0 = time.time()
    result = {
        "environment": environment(torch.device("cpu")),
        "size": size,
        "repeats": repeats,
        "lkg_scale": scale,
        "scenes": {},
    }
    for name in params["scenes"]:
        c = COUNTS[name][:1] if quick else COUNTS[name]
        result["scenes"][name] = bench_scene(name, size, repeats, c, scale, stlpips, log)
    result["targets"] = targets(result)
    result["wall_s"] = time.time() - t0
    log(markdown(result))
    log(json.dumps(result["targets"], indent=2, default=str))
    return Measured(result, *_figures(result))


FULL = {"size": 256, "lkg_scale": 0.5, "repeats": 3, "quick": False, "scenes": ["ct_lkg", "head_4x", "head_1x"]}

BENCHMARK = Benchmark(
    name="references",
    purpose="several reference views: PSNR/SSIM/ST-LPIPS and stage times per reference count, with and without re-cast",
    sweeps="the head CT on lkg_portrait (48 views, 40°), the head at 4× and 1× baseline; references 1, N, auto",
    measure=measure,
    full=FULL,
    smoke={**FULL, "size": 24, "repeats": 1, "scenes": ["head_1x"]},
    tables=lambda record: {"points": markdown(record)},
    script="scripts/bench_references.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_references.json"))
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--lkg-scale", type=float, default=0.5, help="of lkg_portrait's 420x560 views")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="64², one repeat, fewer counts: a smoke run")
    ap.add_argument("--scenes", nargs="*", default=["ct_lkg", "head_4x", "head_1x"])
    args = vars(ap.parse_args(argv))
    out = args.pop("out")
    run_to_file(BENCHMARK, args, out)
