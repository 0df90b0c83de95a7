"""Fit the predicted error's calibration and the planner's cost model (``lfnet/synthesis/calibration.json``).

The study behind ``scripts/calibrate_prediction.py`` (its thin entry point).

On ``data_gen`` scenes that no benchmark reports — phantom subjects other than seed 0 (the benchmarks' head and
heart), random TFs and presets, random baselines and image sizes — every scene is ray-cast in full (the exact light
field, the same render settings) and synthesised with a spread of configurations (references × layers × re-cast
budget); each gives, per view, the measured PSNR and the prediction's raw errors at full resolution and from the
planner's probe, and the measured stage time with the probe's cost terms. The fit:

* per family (``single``, ``layers``, ``references``, and ``probe_*`` for the planner) a scale, with one power, one
  re-cast power and one floor (:func:`lfnet.synthesis.predicted_error.view_mse`), by least squares on the light
  fields' mean PSNR (dB);
* the cost model's coefficients by least squares on the log of the time (``--retime N`` first times the points of
  N scenes again, median of 3 warm calls, on a quieter machine than the error measurement had).

    python scripts/calibrate_prediction.py [--scenes 20] [--data runs/calibration_data.json] [--refit [--retime N]]

``--refit`` fits again from the saved data without casting anything. The fit's residuals (and a leave-one-scene-out
check) are written into the calibration's ``fit`` record.
"""

from __future__ import annotations

import argparse
import datetime
import json
import time
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import least_squares

from lfnet.config.hydra import compose
from lfnet.config.scene import build_camera, build_settings, build_tf, build_volume
from lfnet.render import render
from lfnet.synthesis.pipeline import synthesise, time_synthesis
from lfnet.synthesis.planner import COST_DEFAULTS, cost_terms, probe_features, probe_raw, probe_scene
from lfnet.synthesis.predicted_error import CALIBRATION_FILE, ErrorCalibration, psnr_of
from lfnet.synthesis.references import place_references
from lfnet.synthesis.settings import SynthesisSettings

__all__ = ["CONFIGS", "FAMILIES", "PRESETS", "fit", "fit_cost", "fit_error", "main", "measure_scene", "retime_scene",
           "scene_overrides"]  # fmt: skip

FAMILIES = ("single", "layers", "references")
#: (references, layers, recast); layers 0 = the probe's auto K (skipped when it is 1)
CONFIGS = [(1, 1, 0.0), (1, 1, 0.02), (1, 1, 0.1), (1, 0, 0.0), (1, 0, 0.05), (2, 1, 0.0), (4, 1, 0.0),
           (4, 1, 0.05), (6, 1, 0.0), (9, 1, 0.02), (1, 2, 0.0)]  # fmt: skip
PRESETS = {"head": ["head_skin", "head_mixed", "head_bone", "head_brain"], "heart": ["heart_vessels"]}


def scene_overrides(i: int, rng: np.random.Generator) -> list[str]:
    """Scene ``i``: a phantom subject other than seed 0, a random TF (or, every third scene, a preset), a random
    baseline (0.5× to 4× the default) and size."""
    family = "heart" if i % 3 == 2 else "head"
    tf = f"tf.random_seed={1000 + i}" if i % 3 != 1 else f"tf.preset={rng.choice(PRESETS[family])}"
    size = int(rng.choice([160, 192, 224, 256]))
    base = float(rng.uniform(0.003, 0.024))
    return [f"volume={family}", f"volume.seed={1 + i}", tf, f"camera.baseline={base:.4f}",
            f"camera.width={size}", f"camera.height={size}"]  # fmt: skip


def measure_scene(overrides: list[str], log=print) -> dict:
    cfg = compose("synth", overrides)
    volume = build_volume(cfg.volume)
    tf, camera, settings = build_tf(cfg.tf, volume), build_camera(cfg.camera), build_settings(cfg.render)
    truth = render(volume, tf, camera, views="all", heuristics=(), settings=settings).rgb
    base = SynthesisSettings(render=settings)
    probe_scene(volume, tf, camera, base, "cpu")  # warm-up
    probe = probe_scene(volume, tf, camera, base, "cpu")
    cal = ErrorCalibration()
    raws = {1: probe_raw(probe, False, base, cal), probe.layers: probe_raw(probe, True, base, cal)}
    points = []
    for refs, layers, recast in CONFIGS:
        k = probe.layers if layers == 0 else layers
        if layers == 0 and k == 1:
            continue
        s = base.replace(references=refs, layers=k, recast=recast)
        synthesise(volume, tf, camera, settings=s)  # warm-up
        res = synthesise(volume, tf, camera, settings=s)
        err = (res.lightfield.cpu() - truth).pow(2).mean(dim=(1, 2, 3)).double().numpy()
        views = list(res.reference_views)
        free = [v for v in range(camera.n_views) if v not in views]
        p = res.predicted
        H, W = camera.height, camera.width
        share = np.zeros(camera.n_views)
        if res.recast_pixels.numel():
            share = np.bincount((res.recast_pixels // (H * W)).numpy(), minlength=camera.n_views) / (H * W)
        raw = raws[k] if k in raws else raws[1]
        _, feats = probe_features(raw, place_references(camera.grid, refs).views, camera.grid, [recast])
        pt, pr, ps = feats[recast]
        points.append({
            "references": refs, "layers": k, "recast": recast, "family": p.family, "free": free,
            "measured_mse": err.tolist(), "total": p.raw_total.tolist(), "remaining": p.raw_remaining.tolist(),
            "share": share.tolist(), "probe_total": pt.tolist(), "probe_remaining": pr.tolist(),
            "probe_share": ps.tolist(), "ms": sum(res.timings.values()),
            "terms": cost_terms(probe.ray_ms, probe.warp_ms, camera, refs, k, recast),
        })  # fmt: skip
        mean = np.mean([psnr_of(err[v]) for v in free])
        log(f"  refs {refs} layers {k} recast {recast}: {mean:.2f} dB, {points[-1]['ms']:.0f} ms")
    return {"overrides": overrides, "auto_layers": probe.layers, "points": points}


def _mean_psnr(mse: np.ndarray, free) -> float:
    return float(np.mean([psnr_of(float(mse[v])) for v in free]))


def _model(params, pts, prefix: str):
    """Predicted mean PSNR of each point from the params ``[log floor, power, recast power, log scale per family]``
    (:func:`lfnet.synthesis.predicted_error.view_mse`)."""
    floor, power, rpower = np.exp(params[0]), params[1], params[2]
    out = []
    for p in pts:
        k = np.exp(params[3 + FAMILIES.index(p["family"])])
        t, r, s = (np.asarray(p[prefix + n]) for n in ("total", "remaining", "share"))
        ratio = np.clip(r / np.maximum(t, 1e-12), 1e-6, 1.0)
        mse = k * np.power(t + 1e-8, power) * np.power(ratio, rpower) + floor * (1.0 - s)
        out.append(_mean_psnr(mse, p["free"]))
    return np.array(out)


def fit_error(pts, prefix: str) -> np.ndarray:
    measured = np.array([_mean_psnr(np.asarray(p["measured_mse"]), p["free"]) for p in pts])
    x0 = np.array([np.log(1e-6), 1.0, 1.0] + [0.0] * len(FAMILIES))
    lo = [np.log(1e-9), 0.2, 0.2] + [-15.0] * len(FAMILIES)
    hi = [np.log(1e-2), 2.0, 4.0] + [15.0] * len(FAMILIES)
    return least_squares(lambda q: _model(q, pts, prefix) - measured, x0, bounds=(lo, hi)).x


def fit_cost(pts) -> dict:
    """The cost model's coefficients: least squares on the log of the time (every point weighs by its relative
    error), positive through their logs."""
    names = list(COST_DEFAULTS)
    A = np.array([[p["terms"][n] for n in names] for p in pts])
    y = np.array([p["ms"] for p in pts])
    q = least_squares(lambda q: np.log(A @ np.exp(q) + 1e-6) - np.log(y), np.zeros(len(names))).x
    return dict(zip(names, np.exp(q).tolist(), strict=True))


def retime_scene(scene: dict, repeats: int, log=print) -> None:
    """Time the scene's points again (median of ``repeats`` warm calls) with a fresh probe: the cost model's data
    from a quieter machine than the one that measured the errors."""
    cfg = compose("synth", scene["overrides"])
    volume = build_volume(cfg.volume)
    tf, camera, settings = build_tf(cfg.tf, volume), build_camera(cfg.camera), build_settings(cfg.render)
    base = SynthesisSettings(render=settings)
    probe_scene(volume, tf, camera, base, "cpu")
    probe = probe_scene(volume, tf, camera, base, "cpu")
    for p in scene["points"]:
        s = base.replace(references=p["references"], layers=p["layers"], recast=p["recast"])
        stages, _ = time_synthesis(volume, tf, camera, repeats, settings=s)
        p["ms"] = stages["total"]
        p["terms"] = cost_terms(probe.ray_ms, probe.warp_ms, camera, p["references"], p["layers"], p["recast"])
        log(f"  refs {p['references']} layers {p['layers']} recast {p['recast']}: {p['ms']:.0f} ms")
    scene["retimed"] = repeats


def fit(data: dict) -> dict:
    scenes = data["scenes"]
    pts = [p for sc in scenes for p in sc["points"]]
    measured = np.array([_mean_psnr(np.asarray(p["measured_mse"]), p["free"]) for p in pts])
    full, probe = fit_error(pts, ""), fit_error(pts, "probe_")
    timed = [p for sc in scenes if sc.get("retimed") for p in sc["points"]]
    cost = fit_cost(timed or pts)  # the re-timed scenes' medians, when there are, over the error run's single calls
    # leave one scene out: each scene predicted by the fit of the others
    loo, loo_probe = [], []
    for i in range(len(scenes)):
        rest = [p for j, sc in enumerate(scenes) if j != i for p in sc["points"]]
        mine = scenes[i]["points"]
        meas = np.array([_mean_psnr(np.asarray(p["measured_mse"]), p["free"]) for p in mine])
        loo += list(_model(fit_error(rest, ""), mine, "") - meas)
        loo_probe += list(_model(fit_error(rest, "probe_"), mine, "probe_") - meas)
    scale = {}
    for i, f in enumerate(FAMILIES):
        scale[f], scale["probe_" + f] = float(np.exp(full[3 + i])), float(np.exp(probe[3 + i]))
    res_full = _model(full, pts, "") - measured
    res_probe = _model(probe, pts, "probe_") - measured
    times = np.array([sum(cost[n] * p["terms"][n] for n in cost) for p in timed or pts])
    rel = times / np.array([p["ms"] for p in timed or pts]) - 1

    def stats(r):
        r = np.abs(np.asarray(r))
        return {
            "median_abs_db": float(np.median(r)),
            "within_1_5_db": float(np.mean(r <= 1.5)),
            "max_abs_db": float(r.max()),
        }

    return {
        "name": f"fit-{datetime.date.today().isoformat()}",
        "cap_px": 8.0,
        "factor": 2,
        "floor": float(np.exp(full[0])),
        "scale": scale,
        "fit": {
            "power": float(full[1]),
            "recast_power": float(full[2]),
            "probe_floor": float(np.exp(probe[0])),
            "probe_power": float(probe[1]),
            "probe_recast_power": float(probe[2]),
            "cost": cost,
            "scenes": [sc["overrides"] for sc in scenes],
            "points": len(pts),
            "timed_points": len(timed or pts),
            "residuals": {
                "full": stats(res_full),
                "probe": stats(res_probe),
                "leave_one_scene_out": {"full": stats(loo), "probe": stats(loo_probe)},
                "time_relative": {
                    "median_abs": float(np.median(np.abs(rel))),
                    "within_25pc": float(np.mean(np.abs(rel) <= 0.25)),
                },
            },
            "command": "python scripts/calibrate_prediction.py",
        },
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=18)
    ap.add_argument("--data", type=Path, default=Path("runs/calibration_data.json"))
    ap.add_argument("--out", type=Path, default=CALIBRATION_FILE)
    ap.add_argument("--refit", action="store_true", help="fit again from --data without casting")
    ap.add_argument(
        "--retime",
        type=int,
        default=0,
        metavar="N",
        help="with --refit: time the first N scenes' points again (median of 3) before fitting",
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    if args.refit:
        data = json.loads(args.data.read_text())
        for i, sc in enumerate(data["scenes"][: args.retime]):
            print(f"[retime {i + 1}/{args.retime}] {' '.join(sc['overrides'])}", flush=True)
            retime_scene(sc, 3)
            args.data.write_text(json.dumps(data))
    else:
        data = {"scenes": []}
        if args.data.is_file():  # resume: an interrupted run keeps the scenes it measured
            data = json.loads(args.data.read_text())
        rng = np.random.default_rng(20261222)
        plans = [scene_overrides(i, rng) for i in range(args.scenes)]
        done = {tuple(sc["overrides"]) for sc in data["scenes"]}
        for i, ov in enumerate(plans):
            if tuple(ov) in done:
                continue
            print(f"[{i + 1}/{len(plans)}] {' '.join(ov)}", flush=True)
            t0 = time.perf_counter()
            data["scenes"].append(measure_scene(ov))
            args.data.parent.mkdir(parents=True, exist_ok=True)
            args.data.write_text(json.dumps(data))
            print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    cal = fit(data)
    args.out.write_text(json.dumps(cal, indent=1) + "\n")
    r = cal["fit"]["residuals"]
    print(f"wrote {args.out}: {cal['fit']['points']} points; full {r['full']}; probe {r['probe']}; "
          f"leave-one-scene-out {r['leave_one_scene_out']}; time {r['time_relative']}")  # fmt: skip
    return 0
