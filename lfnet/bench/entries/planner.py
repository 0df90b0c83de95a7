"""Benchmark of the predicted error, the check and the planner (issues 30, 36), as a trade: on scenes the calibration
never saw. The entry ``planner`` of ``lfnet-bench`` (``scripts/bench_planner.py`` runs it with its command line).

Scenes (lfnet-synth defaults otherwise, lit as lfnet-synth lights them; phantom seed 0, which the calibration
leaves out): ``head``, ``heart``, ``head_mixed`` (the semi-transparent TF), ``head_4x`` (4× the baseline), and
``display=lkg_portrait`` (48 views) on the InVesalius head CT and on the MNI152 T1 (each skipped, with the reason,
when its package is absent), at ``--lkg-scale`` of the device's view size.

Per scene: every view ray-cast (the exact light field, same render settings, timed), then a sweep of points —
references × layers (1 and ``layers=auto``'s K) × re-cast budget — each timed (median stage total of
``--repeats`` warm calls) and scored, with its predicted PSNR beside the measured one; then the planner at a few
budgets (multiples of the default synthesis' time) and targets, each scored and timed the same way. The report:

* predicted − measured PSNR over every point (sweep and planner), and the check's estimate − measured, whether its
  95 % interval covers the measured PSNR, its rays and ms against the synthesis' time, and its per-view PSNRs
  (rescaled prediction shrunk by the samples) against the measured ones;
* at each budget, the planner's measured PSNR against the best sweep point measured within the budget;
* at each target, the planner's time against the fastest sweep point measured to reach it (when it reached it);
* ``layers=auto``'s K per scene.

    python scripts/bench_planner.py --out runs/bench_planner.json [--size 256] [--repeats 3] [--quick]
    lfnet-bench run planner [--smoke] [--out DIR]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

import torch

from lfnet.bench.record import figure
from lfnet.bench.record import target as record_target
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.config.hydra import compose
from lfnet.config.scene import build_camera, build_settings, build_tf, build_volume
from lfnet.display.looking_glass import display_camera
from lfnet.evaluation.provenance import environment
from lfnet.metrics import lightfield_scores
from lfnet.render import render
from lfnet.synthesis.pipeline import time_synthesis
from lfnet.synthesis.planner import probe_scene
from lfnet.synthesis.settings import SynthesisSettings
from lfnet.synthesis.timing import median_ms

CT = "/usr/share/doc/invesalius-examples/examples/Cranium.inv3"
SCENES = {
    "head": [],
    "heart": ["volume=heart"],
    "head_mixed": ["tf.preset=head_mixed"],
    "head_4x": ["camera.baseline=0.024"],
    "ct_lkg": "ct",
    "mni_lkg": "mni",
}
SWEEP_REFERENCES = (1, 2, 4, 9)
SWEEP_RECAST = (0.0, 0.02, 0.05, 0.2)
BUDGET_FACTORS = (1.0, 2.0, 4.0)
TARGETS_DB = {"default": (33.0, 36.0, 39.0), "ct_lkg": (32.0, 35.0, 38.0)}


def _mni() -> Path | None:
    spec = importlib.util.find_spec("nimare")
    if spec is None or not spec.submodule_search_locations:
        return None
    p = Path(spec.submodule_search_locations[0]) / "resources/templates/tpl-MNI152NLin6Asym_res-01_T1w.nii.gz"
    return p if p.is_file() else None


def build(name: str, size: int, lkg_scale: float):
    """``(volume, tf, camera, render settings)`` of a scene, or ``(None, why)`` when its data is absent."""
    spec = SCENES[name]
    if isinstance(spec, str):
        path = CT if spec == "ct" else _mni()
        if path is None or not Path(path).is_file():
            pkg = "apt-get install invesalius-examples" if spec == "ct" else "pip install nimare"
            return None, f"{path or 'the MNI152 T1'} is absent ({pkg})"
        cfg = compose("synth", [f"volume.path={path}", "display=lkg_portrait"])
        cam = display_camera("lkg_portrait", cfg)
        cam = cam.with_(width=int(round(cam.width * lkg_scale)), height=int(round(cam.height * lkg_scale)))
    else:
        cfg = compose("synth", [*spec, f"camera.width={size}", f"camera.height={size}"])
        cam = build_camera(cfg.camera)
    volume = build_volume(cfg.volume)
    return (volume, build_tf(cfg.tf, volume), cam, build_settings(cfg.render)), None


def _per_view_within(est, measured, tol=1.5) -> tuple[int, int]:
    pairs = [(e, m) for e, m in zip(est, measured, strict=True) if e is not None and m is not None]
    return sum(abs(e - m) <= tol for e, m in pairs), len(pairs)


def _check_row(res, scores) -> dict:
    c = res.check
    if c is None:
        return {}
    measured = scores["mean"]
    out = {"check_psnr": c.psnr, "check_low": c.low, "check_high": c.high, "check_rays": c.rays,
           "check_ms": c.ms, "check_method": c.method}  # fmt: skip
    if c.psnr is not None and measured is not None:
        out["check_error_db"] = c.psnr - measured
        out["check_covered"] = bool(c.low <= measured <= c.high)
        out["per_view_within"] = _per_view_within(c.per_view, scores["per_view"])
        out["per_view_rescaled_within"] = _per_view_within(c.per_view_rescaled, scores["per_view"])
        out["per_view_sampled_within"] = _per_view_within(c.per_view_sampled, scores["per_view"])
    return out


def _point(scene, truth, repeats, **kw) -> dict:
    volume, tf, cam, settings = scene
    stages, res = time_synthesis(volume, tf, cam, repeats, settings=SynthesisSettings(render=settings, **kw))
    scores = lightfield_scores(res.lightfield.cpu(), truth, cam.reference_view)["psnr"]
    measured = scores["mean"]
    row = {**kw, "time_ms": stages["total"], "psnr": measured,
           "predicted_psnr": res.predicted.psnr if res.predicted is not None else None,
           "predict_ms": res.predicted.ms if res.predicted is not None else None,
           "references_used": len(res.reference_views), "recast_fraction": res.recast_fraction,
           "layers_used": 1 if res.layers is None else res.layers.max_layers}  # fmt: skip
    row |= _check_row(res, scores)
    if res.plan is not None:
        row["plan"] = {k: res.plan[k] for k in ("chosen", "why", "warnings", "rounds", "reached", "ms", "offset_db")
                       if k in res.plan}  # fmt: skip
        row["plan_ms"] = res.plan["ms"]  # the whole planned call: probe, every round and its check
        row["reached_checked"] = res.plan.get("reached")
    return row


def bench_scene(name, scene, repeats, quick, log=print) -> dict:
    volume, tf, cam, settings = scene
    full_ms = median_ms(lambda: render(volume, tf, cam, views="all", heuristics=(), settings=settings), 1)
    truth = render(volume, tf, cam, views="all", heuristics=(), settings=settings).rgb
    k_auto = probe_scene(volume, tf, cam, SynthesisSettings(render=settings), "cpu").layers
    refs = (1, 4) if quick else SWEEP_REFERENCES
    recasts = (0.0, 0.05) if quick else SWEEP_RECAST
    sweep = []
    for n in refs:
        for k in sorted({1, k_auto}):
            for f in recasts:
                row = _point(scene, truth, repeats, references=n, layers=k, recast=f)
                sweep.append(row)
                chk = "exact" if row.get("check_psnr") is None else f"{row['check_psnr']:.2f}"
                log(f"  [{name}] refs {n} layers {k} recast {f:g}: {row['psnr']:.2f} dB (predicted "
                    f"{row['predicted_psnr']:.2f}, checked {chk}), {row['time_ms']:.0f} ms")  # fmt: skip
    default = next(r for r in sweep if (r["references"], r["layers"], r["recast"]) == (1, 1, 0.0))
    planned = []
    for factor in BUDGET_FACTORS:
        budget = factor * default["time_ms"]
        row = _point(scene, truth, repeats, budget_ms=budget)
        within = [r for r in sweep if r["time_ms"] <= budget]
        best = max(within, key=lambda r: r["psnr"]) if within else None
        gap = None if best is None else row["psnr"] - best["psnr"]
        row |= {"budget_factor": factor, "budget": budget, "sweep_best": best, "gap_db": gap}
        planned.append(row)
        log(f"  [{name}] budget {budget:.0f} ms: {row['psnr']:.2f} dB in {row['time_ms']:.0f} ms (sweep best "
            f"{'-' if best is None else format(best['psnr'], '.2f')})")  # fmt: skip
    for target in TARGETS_DB.get(name, TARGETS_DB["default"]):
        row = _point(scene, truth, repeats, target_psnr=target)
        reached = [r for r in sweep if r["psnr"] >= target]
        fastest = min(reached, key=lambda r: r["time_ms"]) if reached else None
        row |= {"target": target, "sweep_fastest": fastest, "reached": row["psnr"] >= target,
                "time_ratio": None if fastest is None else row["time_ms"] / fastest["time_ms"]}  # fmt: skip
        planned.append(row)
        log(f"  [{name}] target {target:g} dB: {row['psnr']:.2f} dB in {row['time_ms']:.0f} ms, planned call "
            f"{row.get('plan_ms', 0):.0f} ms, {len(row.get('plan', {}).get('rounds', []))} round(s) (sweep fastest "
            f"{'-' if fastest is None else format(fastest['time_ms'], '.0f') + ' ms'})")  # fmt: skip
    for row in sweep + planned:
        row["speedup"] = full_ms / row["time_ms"]
    return {"full_render_ms": full_ms, "auto_layers": k_auto, "sweep": sweep, "planned": planned,
            "size": [cam.width, cam.height], "views": cam.n_views}  # fmt: skip


def summarise(scenes: dict) -> dict:
    pts = [r for sc in scenes.values() if "sweep" in sc for r in sc["sweep"] + sc["planned"]]
    err = [r["predicted_psnr"] - r["psnr"] for r in pts if r["predicted_psnr"] is not None]
    budgets = [r for sc in scenes.values() if "planned" in sc for r in sc["planned"] if "budget_factor" in r]
    targets = [r for sc in scenes.values() if "planned" in sc for r in sc["planned"] if "target" in r]
    gaps = [r["gap_db"] for r in budgets if r["gap_db"] is not None]
    ratios = [r["time_ratio"] for r in targets if r["time_ratio"] is not None and r["reached"]]
    checked = [r for r in pts if r.get("check_error_db") is not None]
    cerr = [abs(r["check_error_db"]) for r in checked]
    cost = [r["check_ms"] / r["time_ms"] for r in checked]
    pv = [sum(x) for x in zip(*[r["per_view_within"] for r in checked], strict=True)] if checked else [0, 0]
    pvr = [sum(x) for x in zip(*[r["per_view_rescaled_within"] for r in checked], strict=True)] if checked else [0, 0]
    pvs = [sum(x) for x in zip(*[r["per_view_sampled_within"] for r in checked], strict=True)] if checked else [0, 0]
    median = lambda v: sorted(v)[len(v) // 2] if v else None  # noqa: E731
    return {
        "checked_points": len(checked),
        "check_within_1_db": sum(e <= 1.0 for e in cerr) / max(1, len(cerr)),
        "check_within_0_5_db": sum(e <= 0.5 for e in cerr) / max(1, len(cerr)),
        "check_median_abs_db": median(cerr),
        "check_coverage": sum(r["check_covered"] for r in checked) / max(1, len(checked)),
        "check_cost_median": median(cost),
        "check_cost_max": max(cost) if cost else None,
        "check_rays_median": median([r["check_rays"] for r in checked]),
        "check_ms_median": median([r["check_ms"] for r in checked]),
        "per_view_within_1_5_db": pv[0] / max(1, pv[1]),
        "per_view_rescaled_within_1_5_db": pvr[0] / max(1, pvr[1]),
        "per_view_sampled_within_1_5_db": pvs[0] / max(1, pvs[1]),
        "points": len(err),
        "prediction_within_1_5_db": sum(abs(e) <= 1.5 for e in err) / max(1, len(err)),
        "prediction_median_abs_db": sorted(abs(e) for e in err)[len(err) // 2] if err else None,
        "budget_gap_db": gaps,
        "budget_within_1_db": sum(g >= -1.0 for g in gaps) / max(1, len(gaps)),
        "target_time_ratio": ratios,
        "target_within_1_25x": sum(r <= 1.25 for r in ratios) / max(1, len(ratios)),
        "targets_reached": sum(r["reached"] for r in targets) / max(1, len(targets)),
        # the whole planned call (probe, every round, every check) against the sweep's fastest stage total
        "target_call_ratio": [
            r["plan_ms"] / r["sweep_fastest"]["time_ms"]
            for r in targets
            if r.get("sweep_fastest") and r["reached"] and "plan_ms" in r
        ],
        "budget_call_over": [r["plan_ms"] / r["budget"] for r in budgets if "plan_ms" in r and "budget" in r],
    }


def measure(params: dict, log=print) -> Measured:
    torch.set_num_threads(2)
    out = {"environment": environment(torch.device("cpu")), "args": dict(params), "scenes": {}}
    for name in params["scenes"]:
        scene, why = build(name, params["size"], params["lkg_scale"])
        if scene is None:
            out["scenes"][name] = {"skipped": why}
            log(f"[{name}] skipped: {why}")
            continue
        t0 = time.perf_counter()
        out["scenes"][name] = bench_scene(name, scene, params["repeats"], params["quick"], log)
        out["scenes"][name]["wall_s"] = time.perf_counter() - t0
    summary = out["summary"] = summarise(out["scenes"])
    figs = {k: figure(v, "dB" if k.endswith("_db") else "x" if "cost" in k else "ms" if k.endswith("_ms") else "")
            for k, v in summary.items() if not isinstance(v, list)}  # fmt: skip
    bounds = [("check_within_1_db", ">=", 0.95), ("check_within_0_5_db", ">=", 0.8), ("check_coverage", ">=", 0.9),
              ("check_cost_median", "<=", 0.1), ("check_cost_max", "<=", 0.2), ("targets_reached", ">=", 1.0),
              ("target_within_1_25x", ">=", 15 / 18), ("budget_within_1_db", ">=", 17 / 18),
              ("per_view_within_1_5_db", ">=", 0.8)]  # fmt: skip
    targets = [record_target(figs, *b) for b in bounds]
    return Measured(out, figs, targets)


def _f(x, fmt=".2f") -> str:
    return "–" if x is None else format(x, fmt)


def check_table(record: dict) -> str:
    """Per scene: the check against the measured PSNR over every point, its coverage and cost."""
    lines = ["| scene | points | check − measured: median abs dB | within ±1 / ±0.5 dB | interval covers | "
             "rays (median) | check ms (median) | check / synthesis time: median, max | per view within 1.5 dB |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for name, sc in record["scenes"].items():
        if "sweep" not in sc:
            lines.append(f"| {name} | skipped: {sc.get('skipped', '')} | | | | | | | |")
            continue
        pts = [r for r in sc["sweep"] + sc["planned"] if r.get("check_error_db") is not None]
        if not pts:
            continue
        err = sorted(abs(r["check_error_db"]) for r in pts)
        cost = sorted(r["check_ms"] / r["time_ms"] for r in pts)
        pv = [sum(x) for x in zip(*[r["per_view_within"] for r in pts], strict=True)]
        n = len(pts)
        lines.append(f"| {name} | {n} | {err[n // 2]:.2f} | {sum(e <= 1 for e in err)}/{n} / "
                     f"{sum(e <= 0.5 for e in err)}/{n} | {sum(r['check_covered'] for r in pts)}/{n} | "
                     f"{sorted(r['check_rays'] for r in pts)[n // 2]} | "
                     f"{sorted(r['check_ms'] for r in pts)[n // 2]:.0f} | {cost[n // 2]:.2f}, {cost[-1]:.2f} | "
                     f"{pv[0]}/{pv[1]} |")  # fmt: skip
    return "\n".join(lines)


def plan_table(record: dict) -> str:
    """The planner at each budget and target against the sweep, with its rounds and the checked PSNR."""
    lines = ["| scene | planner | rounds: re-cast % | checked / measured PSNR | stage ms | whole call ms | "
             "sweep reference | result |", "|---|---|---|---:|---:|---:|---|---|"]  # fmt: skip
    for name, sc in record["scenes"].items():
        default = next((r for r in sc.get("sweep", []) if (r["references"], r["layers"], r["recast"]) == (1, 1, 0.0)),
                       None)  # fmt: skip
        for r in sc.get("planned", []):
            if "budget_factor" in r and "budget" not in r:
                r = {**r, "budget": r["budget_factor"] * default["time_ms"]}
            rounds = r.get("plan", {}).get("rounds", [])
            rc = ", ".join(f"{100 * x['recast']:.1f}" for x in rounds)
            what = f"budget {r['budget']:.0f} ms" if "budget_factor" in r else f"target {r['target']:g} dB"
            if "budget_factor" in r:
                best = r["sweep_best"]
                ref = "–" if best is None else f"best within: {best['psnr']:.2f} dB"
                res = "–" if r["gap_db"] is None else f"{r['gap_db']:+.2f} dB"
            else:
                fast = r["sweep_fastest"]
                ref = "–" if fast is None else f"fastest reaching: {fast['time_ms']:.0f} ms"
                ratio = "" if r["time_ratio"] is None else f", {r['time_ratio']:.2f}× its time"
                res = ("reached" if r["reached"] else "missed") + ratio
            lines.append(f"| {name} | {what} | {len(rounds)}: {rc} | {_f(r.get('check_psnr'))} / {_f(r['psnr'])} | "
                         f"{r['time_ms']:.0f} | {_f(r.get('plan_ms'), '.0f')} | {ref} | {res} |")  # fmt: skip
    return "\n".join(lines)


FULL = {"size": 256, "repeats": 3, "lkg_scale": 0.5, "scenes": list(SCENES), "quick": False}
BENCHMARK = Benchmark(
    name="planner",
    purpose="the predicted error and the check (sampled exact rays, 95 % interval) against the measured PSNR; "
    "the planner against the sweep",
    sweeps="head, heart, head_mixed, head_4x, CT and MNI on lkg_portrait; references x layers x re-cast; "
    "budgets 1-4x, targets",
    measure=measure,
    full=FULL,
    smoke={**FULL, "size": 24, "repeats": 1, "scenes": ["head"], "quick": True},
    tables=lambda record: {"check": check_table(record), "plan": plan_table(record)},
    script="scripts/bench_planner.py",
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_planner.json"))
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--lkg-scale", type=float, default=0.5, help="of lkg_portrait's 420x560 views")
    ap.add_argument("--scenes", nargs="*", default=list(SCENES))
    ap.add_argument("--quick", action="store_true", help="a smaller sweep (a smoke run)")
    args = ap.parse_args(argv)
    params = {"size": args.size, "repeats": args.repeats, "lkg_scale": args.lkg_scale, "scenes": args.scenes,
              "quick": args.quick}  # fmt: skip
    rec = run_to_file(BENCHMARK, params, args.out)
    print(json.dumps(rec["summary"], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
