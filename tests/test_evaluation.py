"""Evaluation (issue #6): method specs, scoring against the stored light fields, outputs, timing, the sweep's rule.

The end-to-end fixtures (``tests/eval_fixtures.py``, shared with ``test_report.py``) make a tiny data set
(``preset=tiny``, head family), a one-step-trained AngularEDSR checkpoint, and run ``lfnet-eval`` in-process with
warping, an Identity model and the checkpoint, then a minimal speed/accuracy sweep.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import lfnet.learn.models
from lfnet.config.hydra import compose
from lfnet.dataset.reader import LightFieldDataset, open_dataset
from lfnet.evaluation.methods import Method, parse_method, parse_methods, predict
from lfnet.evaluation.scoring import pick_indices
from lfnet.evaluation.sweep import AXES, expand_points, pareto_front, recommend
from lfnet.metrics import lightfield_scores
from lfnet.synthesis.disparity import zbuffer_to_disparity
from lfnet.synthesis.pipeline import TIMING_KEYS
from lfnet.synthesis.warp import warp_light_field

from .eval_fixtures import NET_KW, _one_step_checkpoint

SPLITS = ("train", "unseen_volume", "unseen_tf")


# ---------------------------------------------------------------- method specs
@pytest.mark.parametrize(
    ("spec", "want"),
    [
        ("warp:two_layer", Method("warp:two_layer")),
        ("warp:peak+refine3", Method("warp:peak+refine3", "peak", 3)),
        ("ckpt:runs/a/last.ckpt", Method("ckpt:last", checkpoint="runs/a/last.ckpt")),
        ("ckpt:x.ckpt+threshold+refine1", Method("ckpt:x+threshold+refine1", "threshold", 1, checkpoint="x.ckpt")),
        ("model:lfnet.learn.models.Identity", Method("model:Identity", model="lfnet.learn.models.Identity")),
        ({"name": "mine", "heuristic": "expected", "refine_steps": 2}, Method("mine", "expected", 2)),
    ],
)
def test_parse_method(spec, want):
    assert parse_method(spec) == want


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("warp:depth", "unknown depth heuristic"),
        ("two_layer", "bad method"),
        ("warp:two_layer+refineX", "cannot read"),
        ({"heuristic": "peak"}, "needs a 'name'"),
        ({"name": "a", "colour": 1}, "unknown keys"),
        ({"name": "a", "checkpoint": "x", "model": "y"}, "either checkpoint or model"),
    ],
)
def test_parse_method_rejects(spec, match):
    with pytest.raises(ValueError, match=match):
        parse_method(spec)


def test_repeated_names_are_numbered():
    names = [m.name for m in parse_methods(["ckpt:a/last.ckpt", "ckpt:b/last.ckpt", "warp:peak"])]
    assert names == ["ckpt:last", "ckpt:last#2", "warp:peak"]
    with pytest.raises(ValueError, match="no methods"):
        parse_methods([])


def test_pick_indices():
    assert pick_indices(5, None) == [0, 1, 2, 3, 4]
    assert pick_indices(5, 9) == [0, 1, 2, 3, 4]
    assert pick_indices(9, 3) == [0, 4, 8]
    assert pick_indices(9, 1) == [0]
    with pytest.raises(ValueError, match="max_samples"):
        pick_indices(9, 0)


# ---------------------------------------------------------------- the sweep's rule (exact answers)
def _pt(label, t, q, family="synthesis", comparable=True):
    return {
        "label": label,
        "family": family,
        "time_ms": t,
        "psnr": q,
        "comparable": comparable,
        **dict.fromkeys(AXES),
    }


def test_pareto_front_and_recommendation():
    pts = [
        _pt("a", 10, 30.0),
        _pt("b", 20, 29.0),
        _pt("c", 5, 29.8),
        _pt("d", 40, 31.0),
        _pt("e", 1, None),
        _pt("f", 2, 35.0, comparable=False),
        _pt("g", 400, 45.0, "raycast"),
        _pt("h", 10, 30.0),
    ]
    # b is dominated by a and c; e has no PSNR; f is at another image size; a and h tie: neither dominates
    assert pareto_front(pts) == [2, 0, 7, 3, 6]
    rec = recommend(pts, rule_db=0.5)
    # best synthesis PSNR 31.0 (d); within 0.5 dB: only d -> d; with 1.25 dB: a, c, d, h -> c (fastest)
    assert (rec["label"], rec["best_psnr"]) == ("d", 31.0)
    assert recommend(pts, rule_db=1.25)["label"] == "c"
    assert "0.5 dB" in rec["rule"] and rec["raycast_points_faster_and_better"] == []
    assert recommend([_pt("e", 1, None)])["index"] is None


def test_expand_points_one_at_a_time():
    pts = expand_points(
        {
            "base": {"size": 32},
            "axes": {"heuristic": ["two_layer", "peak"], "size": [48]},
            "extra": [{"step_voxels": 1.0, "refine_steps": 2}],
            "raycast": {"step_voxels": [1.0]},
        }
    )
    assert [p["label"] for p in pts] == ["base", "peak", "48²", "step 1 vox, refine 2", "ray-cast all, step 1 vox"]
    assert [p["comparable"] for p in pts] == [True, True, False, True, True]
    assert pts[1]["heuristic"] == "peak" and pts[1]["size"] == 32 and pts[2]["heuristic"] == "two_layer"
    with pytest.raises(ValueError, match="unknown sweep axis"):
        expand_points({"axes": {"colour": [1]}})


# ---------------------------------------------------------------- end to end (the fixtures: tests/eval_fixtures.py)


def test_hand_made_one_step_checkpoint_loads(tiny_data, tmp_path):
    """The fallback checkpoint is in load_network's format, and its one step moved the weights."""
    path = _one_step_checkpoint(tiny_data, tmp_path / "one_step.ckpt")
    net = lfnet.learn.models.load_network(path)
    assert isinstance(net, lfnet.learn.models.AngularEDSR) and net.grid == (8, 8) and not net.training
    torch.manual_seed(0)
    init = lfnet.learn.models.AngularEDSR(grid=(8, 8), **NET_KW).state_dict()
    trained = {k: v.contiguous() for k, v in net.state_dict().items()}
    assert init.keys() == trained.keys()
    assert any(not torch.equal(init[k], trained[k]) for k in init)


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_eval_outputs_follow_the_contract(eval_run, tiny_data):
    metrics = json.loads((eval_run / "metrics.json").read_text())
    assert tuple(metrics) == SPLITS
    names = ["warp:two_layer", "warp:threshold+refine2", "model:Identity", f"ckpt:{Path(_ckpt_name(eval_run)).stem}"]
    for per_method in metrics.values():
        assert list(per_method) == names
        n = 2
        for e in per_method.values():
            assert {e["psnr"]["n"], e["ssim"]["n"]} == {n}
            assert e["lpips"] is None or e["lpips"]["n"] == n
            if e["lpips"] is None:
                assert e["lpips_unavailable"]
            # ST-LPIPS under its own name; the tiny data set's 16² views are below its 21² minimum
            assert e["st_lpips"] is None and e["st_lpips_unavailable"].startswith("ST-LPIPS failed on (16, 16) images")
            assert len(e["per_view"]["psnr"]) == len(e["per_view"]["ssim"]) == 64
        warp = per_method["warp:two_layer"]
        # the reference view is reproduced exactly by the warp: PSNR +inf -> null; SSIM 1
        assert warp["per_view"]["psnr"][36] is None and warp["per_view"]["ssim"][36] == pytest.approx(1.0)
        # Identity adds a zero residual: bit-identical scores
        assert (
            per_method["model:Identity"]["psnr"] == warp["psnr"]
            and per_method["model:Identity"]["ssim"] == warp["ssim"]
        )
    rows = _csv(eval_run / "metrics.csv")
    assert len(rows) == len(SPLITS) * len(names) * 2 and set(rows[0]) == {
        "split",
        "method",
        "metric",
        "mean",
        "std",
        "n",
    }
    per_lf = _csv(eval_run / "per_lightfield.csv")
    assert len(per_lf) == len(SPLITS) * 2 * len(names)
    assert list(per_lf[0])[:7] == ["split", "method", "index", "volume_id", "tf_id", "psnr", "ssim"]
    assert json.loads((eval_run / "run.json").read_text())["st_lpips"] == {"available": True, "reason": None}


def _ckpt_name(eval_run: Path) -> str:
    run = json.loads((eval_run / "run.json").read_text())
    return next(m["checkpoint"] for m in run["methods"] if m["kind"] == "ckpt")


def test_eval_scores_equal_a_direct_computation(eval_run, tiny_data):
    """One light field re-scored by hand: stored reference view → Z-buffer → disparity → warp → metrics."""
    ds = LightFieldDataset(tiny_data, "unseen_tf")
    item = ds[1]
    cam = item["camera"]
    target = item["lightfield"].float() / 255
    disp = zbuffer_to_disparity(item["depth"]["threshold"], cam).float()
    warped = warp_light_field(target[cam.reference_view][None], disp[None], cam.grid, refine_steps=2)[0]
    want = lightfield_scores(warped, target, cam.reference_view)
    row = next(
        r
        for r in _csv(eval_run / "per_lightfield.csv")
        if r["split"] == "unseen_tf" and r["index"] == "1" and r["method"] == "warp:threshold+refine2"
    )
    assert float(row["psnr"]) == pytest.approx(want["psnr"]["mean"], rel=1e-12)
    assert float(row["ssim"]) == pytest.approx(want["ssim"]["mean"], rel=1e-12)
    assert (row["volume_id"], row["tf_id"]) == (item["volume_id"], item["tf_id"])
    ds.close()


def test_trained_checkpoint_changes_the_light_field(eval_run):
    import numpy as np

    with np.load(eval_run / "examples" / "train.npz") as z:
        meta = json.loads(str(z["meta"]))
        ck = next(j for j, m in enumerate(meta["methods"]) if m.startswith("ckpt:"))
        ident = meta["methods"].index("model:Identity")
        assert np.abs(z[f"residual_{ck}"].astype(np.float32)).max() > 0
        assert np.abs(z[f"residual_{ident}"].astype(np.float32)).max() == 0
        assert z["target"].shape == (2, 2, 3, 16, 16) and z["target"].dtype == np.uint8
    assert meta["labels"] == ["low", "high"] and meta["views"] == [0, 63]  # two light fields per split


def test_timings_table1(eval_run):
    t = json.loads((eval_run / "timings.json").read_text())
    assert "unavailable" not in t, t.get("unavailable")
    for name, m in t["methods"].items():
        assert set(TIMING_KEYS) | {"total", "full_render", "speedup"} <= set(m)
        assert m["total"] == pytest.approx(sum(m[k] for k in TIMING_KEYS))
        assert m["speedup"] == pytest.approx(m["full_render"] / m["total"])
        assert (m["cnn"] == 0.0) == name.startswith("warp:")
        assert all(math.isfinite(m[k]) and m[k] >= 0 for k in TIMING_KEYS)
    run = json.loads((eval_run / "run.json").read_text())
    assert {"host", "device", "commit", "created"} <= set(run) and run["data"]["preset"] == "tiny"


def test_sweep_outputs(eval_run):
    sw = json.loads((eval_run / "sweep" / "sweep.json").read_text())
    labels = [p["label"] for p in sw["points"]]
    assert labels == ["base", "peak", "CNN 4x8", "ray-cast all, step 2 vox", "plan 50 ms", "plan 30 dB"]
    plans = [p for p in sw["points"] if p["family"] == "plan"]
    assert all(set(p["plan"]["chosen"]) >= {"references", "layers", "recast"} and p["plan"]["why"] for p in plans)
    assert all(p["predicted_psnr"] > 0 for p in sw["points"] if p["family"] in ("synthesis", "plan"))
    cnn = sw["points"][2]
    assert cnn["psnr"] is None and "untrained" in cnn["note"] and cnn["time_ms"] > 0
    assert all(p["psnr"] is not None and math.isfinite(p["psnr"]) for i, p in enumerate(sw["points"]) if i != 2)
    assert sw["pareto_front"] == pareto_front(sw["points"]) and sw["recommendation"]["rule"]
    assert len(_csv(eval_run / "sweep" / "sweep.csv")) == 6
    assert (eval_run / "sweep" / "figures" / "speed_accuracy.png").stat().st_size > 0


def test_cli_rejects_bad_method(tmp_path):
    exe = Path(sys.executable).with_name("lfnet-eval")
    r = subprocess.run(
        [str(exe), f"data.root={tmp_path}", "methods=[warp:nonsense]", f"out={tmp_path / 'o'}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and r.stderr.startswith("error:"), r.stderr


class _Split(list):
    split = "train"


def _upsampled_item(root: Path, size: int = 32) -> dict:
    """A data-set item resampled to ``size``² (same camera otherwise): big enough for AlexNet's pooling."""
    ds = LightFieldDataset(root, "train")
    item = ds[0]
    ds.close()
    lf = torch.nn.functional.interpolate(item["lightfield"].float(), size=(size, size), mode="nearest")
    depth = {k: torch.nn.functional.interpolate(v[None], size=(size, size), mode="nearest")[0]
             for k, v in item["depth"].items()}  # fmt: skip
    return {**item, "lightfield": lf.to(torch.uint8), "depth": depth,
            "camera": item["camera"].with_(width=size, height=size)}  # fmt: skip


@pytest.mark.filterwarnings("ignore::UserWarning:torchvision")
def test_lpips_is_filled_in_or_reported_unavailable(tiny_data):
    from lfnet.evaluation.scoring import evaluate_split
    from lfnet.metrics import LpipsMetric

    lp = LpipsMetric.create(random_backbone=True)  # random weights: the plumbing, not LPIPS values
    if not lp.available:
        pytest.skip(lp.reason)
    methods = [Method("warp:two_layer")]
    small = LightFieldDataset(tiny_data, "train")
    res = evaluate_split(small, methods, {}, [0], torch.device("cpu"), lp, log=lambda *a: None)
    small.close()
    e = res["metrics"]["warp:two_layer"]
    assert e["lpips"] is None and e["lpips_unavailable"].startswith("LPIPS failed on (16, 16) images")
    assert "lpips" not in res["rows"][0]

    item = _upsampled_item(tiny_data)
    res = evaluate_split(_Split([item]), methods, {}, [0], torch.device("cpu"), lp, log=lambda *a: None)
    e = res["metrics"]["warp:two_layer"]
    out = predict(item, methods, {}, torch.device("cpu"))["warp:two_layer"]["out"]
    per_view = lp(out, item["lightfield"].float() / 255).tolist()
    want = sum(v for i, v in enumerate(per_view) if i != 36) / 63
    assert e["lpips"]["n"] == 1 and e["lpips"]["mean"] == pytest.approx(want, rel=1e-9)
    assert "lpips_unavailable" not in e and res["rows"][0]["lpips"] == pytest.approx(want, rel=1e-9)


@pytest.mark.filterwarnings("ignore::UserWarning:torchvision")
def test_st_lpips_is_scored_under_its_own_name(tiny_data):
    """ST-LPIPS next to (and independent of) LPIPS: the mean over views without the reference view, per light field,
    in metrics.json's entry, the per-light-field rows and metrics.csv's rows."""
    from lfnet.evaluation.outputs import metrics_rows
    from lfnet.evaluation.scoring import evaluate_split
    from lfnet.metrics import StLpipsMetric

    st = StLpipsMetric.create()
    if not st.available:
        pytest.skip(st.reason)
    methods = [Method("warp:two_layer")]
    item = _upsampled_item(tiny_data)
    res = evaluate_split(_Split([item]), methods, {}, [0], torch.device("cpu"), None, log=lambda *a: None, st_lpips=st)
    e = res["metrics"]["warp:two_layer"]
    out = predict(item, methods, {}, torch.device("cpu"))["warp:two_layer"]["out"]
    per_view = st(out, item["lightfield"].float() / 255).tolist()
    assert per_view[36] == 0.0  # the reference view is the warp's exact copy
    want = sum(v for i, v in enumerate(per_view) if i != 36) / 63
    assert e["st_lpips"]["n"] == 1 and e["st_lpips"]["mean"] == pytest.approx(want, rel=1e-9) and want > 0
    assert res["rows"][0]["st_lpips"] == pytest.approx(want, rel=1e-9) and res["st_lpips_reason"] is None
    assert e["lpips"] is None and e["lpips_unavailable"] == "not requested" and "lpips" not in res["rows"][0]
    assert [r["metric"] for r in metrics_rows({"train": res["metrics"]})] == ["psnr", "ssim", "st_lpips"]


def test_recast_method_spec_is_parsed():
    m = parse_method("warp:two_layer+recast0.05")
    assert m.recast == 0.05 and m.heuristic == "two_layer" and m.kind == "warp"
    assert parse_method("warp:peak+refine2+recastauto").recast == "auto"
    with pytest.raises(ValueError, match="recast must be"):
        parse_method("warp:two_layer+recast1.5")


def test_recast_method_needs_the_scene(tiny_data):
    ds = open_dataset(tiny_data)["unseen_volume"]
    item = ds[0]
    with pytest.raises(ValueError, match="needs the data set's scenes"):
        predict(item, [parse_method("warp:two_layer+recast0.1")], {}, torch.device("cpu"))


def test_recast_method_reaches_the_stored_truth_at_full_budget(tiny_data):
    from data_gen.scenes import dataset_scene

    ds = open_dataset(tiny_data)["unseen_volume"]
    item = ds[0]
    scene = dataset_scene(ds.manifest, item, {})
    out = predict(item, [parse_method("warp:two_layer+recast1.0")], {}, torch.device("cpu"), scene)
    got = out["warp:two_layer+recast1.0"]["out"]
    target = item["lightfield"].float() / 255.0
    assert (got - target).abs().max() <= 0.5 / 255 + 1e-6  # the stored light field is the same render, quantised


def test_sweep_scores_st_lpips_from_21_pixels(tmp_path):
    """ST-LPIPS per sweep point against the exact light field's cached features: 0 for the exact render itself,
    positive for the warp, None with the reason below 21² px; in sweep.csv and the table."""
    from lfnet.evaluation.sweep import run_sweep, sweep_table

    sweep = compose("eval", ["speed_accuracy=fast"]).speed_accuracy
    sweep.scenes[0].volume.shape = [24, 24, 24]
    sweep.base.size, sweep.axes, sweep.oracle = 24, {"size": [16]}, []
    for key in ("step_voxels", "early_termination", "empty_space_skipping", "dtype"):  # the exact settings ...
        sweep.base[key] = sweep.exact[key]
    sweep.raycast.step_voxels = [float(sweep.exact.step_voxels)]  # ... so this point is the exact light field
    res = run_sweep(sweep, tmp_path, log=lambda *a: None)
    by = {p["label"]: p for p in res["points"]}
    if not res["st_lpips"]["available"]:
        pytest.skip(res["st_lpips"]["reason"])
    base, small = by["base"], next(p for p in res["points"] if p["size"] == 16)
    cast = next(p for p in res["points"] if p["family"] == "raycast")
    assert base["st_lpips"] > 0 and cast["st_lpips"] == pytest.approx(0.0, abs=1e-6)
    assert small["st_lpips"] is None and "21" in small["st_lpips_note"]
    rows = _csv(tmp_path / "sweep.csv")
    assert "st_lpips" in rows[0] and "ST-LPIPS" in sweep_table(res)


def test_eval_method_with_references_is_parsed_run_and_written(tiny_data, tmp_path):
    from lfnet.cli.evaluate import evaluate_cmd

    m = parse_method("warp:two_layer+refs2+recast0.05")
    assert (m.references, m.recast, m.needs_scene) == (2, 0.05, True)
    assert parse_method("warp:peak+refsauto").references == "auto"
    with pytest.raises(ValueError, match="references must be"):
        parse_method("warp:two_layer+refs0")
    cfg = compose("eval", [f"data.root={tiny_data}", f"out={tmp_path}", "max_samples=1", "timing.repeats=1",
                           "methods=[warp:two_layer,warp:two_layer+refs2]"])  # fmt: skip
    evaluate_cmd(cfg)
    run = json.loads((tmp_path / "run.json").read_text())
    assert {m["name"]: m["references"] for m in run["methods"]} == {"warp:two_layer": 1, "warp:two_layer+refs2": 2}
    assert "warp:two_layer+refs2" in (tmp_path / "metrics.csv").read_text()
