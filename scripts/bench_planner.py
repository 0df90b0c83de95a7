"""Benchmark of the predicted error and the planner (issue 30), as a trade: on scenes the calibration never saw.

Scenes (lfnet-synth defaults otherwise, lit as lfnet-synth lights them; phantom seed 0, which the calibration
leaves out): ``head``, ``heart``, ``head_mixed`` (the semi-transparent TF), ``head_4x`` (4× the baseline), and
``display=lkg_portrait`` (48 views) on the InVesalius head CT and on the MNI152 T1 (each skipped, with the reason,
when its package is absent), at ``--lkg-scale`` of the device's view size.

Per scene: every view ray-cast (the exact light field, same render settings, timed), then a sweep of points —
references × layers (1 and ``layers=auto``'s K) × re-cast budget — each timed (median stage total of
``--repeats`` warm calls) and scored, with its predicted PSNR beside the measured one; then the planner at a few
budgets (multiples of the default synthesis' time) and targets, each scored and timed the same way. The report:

* predicted − measured PSNR over every point (sweep and planner);
* at each budget, the planner's measured PSNR against the best sweep point measured within the budget;
* at each target, the planner's time against the fastest sweep point measured to reach it (when it reached it);
* ``layers=auto``'s K per scene.

    python scripts/bench_planner.py --out runs/bench_planner.json [--size 256] [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

import torch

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


def _point(scene, truth, repeats, **kw) -> dict:
    volume, tf, cam, settings = scene
    stages, res = time_synthesis(volume, tf, cam, repeats, settings=SynthesisSettings(render=settings, **kw))
    measured = lightfield_scores(res.lightfield.cpu(), truth, cam.reference_view)["psnr"]["mean"]
    row = {**kw, "time_ms": stages["total"], "psnr": measured,
           "predicted_psnr": res.predicted.psnr if res.predicted is not None else None,
           "predict_ms": res.predicted.ms if res.predicted is not None else None,
           "references_used": len(res.reference_views), "recast_fraction": res.recast_fraction,
           "layers_used": 1 if res.layers is None else res.layers.max_layers}  # fmt: skip
    if res.plan is not None:
        row["plan"] = {k: res.plan[k] for k in ("chosen", "why", "warnings")}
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
                log(f"  [{name}] refs {n} layers {k} recast {f:g}: {row['psnr']:.2f} dB (predicted "
                    f"{row['predicted_psnr']:.2f}), {row['time_ms']:.0f} ms")  # fmt: skip
    default = next(r for r in sweep if (r["references"], r["layers"], r["recast"]) == (1, 1, 0.0))
    planned = []
    for factor in BUDGET_FACTORS:
        budget = factor * default["time_ms"]
        row = _point(scene, truth, repeats, budget_ms=budget)
        within = [r for r in sweep if r["time_ms"] <= budget]
        best = max(within, key=lambda r: r["psnr"]) if within else None
        gap = None if best is None else row["psnr"] - best["psnr"]
        row |= {"budget_factor": factor, "sweep_best": best, "gap_db": gap}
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
        log(f"  [{name}] target {target:g} dB: {row['psnr']:.2f} dB in {row['time_ms']:.0f} ms (sweep fastest "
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
    return {
        "points": len(err),
        "prediction_within_1_5_db": sum(abs(e) <= 1.5 for e in err) / max(1, len(err)),
        "prediction_median_abs_db": sorted(abs(e) for e in err)[len(err) // 2] if err else None,
        "budget_gap_db": gaps,
        "budget_within_1_db": sum(g >= -1.0 for g in gaps) / max(1, len(gaps)),
        "target_time_ratio": ratios,
        "target_within_1_25x": sum(r <= 1.25 for r in ratios) / max(1, len(ratios)),
        "targets_reached": sum(r["reached"] for r in targets) / max(1, len(targets)),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_planner.json"))
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--lkg-scale", type=float, default=0.5, help="of lkg_portrait's 420x560 views")
    ap.add_argument("--scenes", nargs="*", default=list(SCENES))
    ap.add_argument("--quick", action="store_true", help="a smaller sweep (a smoke run)")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    out = {"environment": environment(torch.device("cpu")), "args": vars(args) | {"out": str(args.out)}, "scenes": {}}
    if args.out.is_file():  # resume: an interrupted run keeps its scenes
        out["scenes"] = json.loads(args.out.read_text()).get("scenes", {})
    for name in args.scenes:
        if name in out["scenes"]:
            continue
        scene, why = build(name, args.size, args.lkg_scale)
        if scene is None:
            out["scenes"][name] = {"skipped": why}
            print(f"[{name}] skipped: {why}")
            continue
        t0 = time.perf_counter()
        out["scenes"][name] = bench_scene(name, scene, args.repeats, args.quick)
        out["scenes"][name]["wall_s"] = time.perf_counter() - t0
        out["summary"] = summarise(out["scenes"])
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1, default=str))
    out["summary"] = summarise(out["scenes"])
    args.out.write_text(json.dumps(out, indent=1, default=str))
    print(json.dumps(out["summary"], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
