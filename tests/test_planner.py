"""The predicted error, ``layers=auto`` and the planner (issue 30; DESIGN §7)."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import torch

from lfnet.cli.synth import synth
from lfnet.config.hydra import compose
from lfnet.evaluation.methods import parse_method
from lfnet.lightfield import view_offsets
from lfnet.metrics import lightfield_scores
from lfnet.render import render
from lfnet.synthesis.pipeline import synthesise
from lfnet.synthesis.planner import PLAN_RECAST, auto_layer_count, candidate_settings, probe_scene
from lfnet.synthesis.predicted_error import (
    PSNR_CAP,
    ErrorCalibration,
    load_calibration,
    misplacement_error,
    summarise_prediction,
)
from lfnet.synthesis.settings import SynthesisSettings, parse_layers, parse_target

from .conftest import blob_volume
from .test_layers import slab_camera, slab_scene
from .test_synth import TINY


def _blob_scene(baseline=0.03, size=32):
    from lfnet.camera import LightFieldCamera
    from lfnet.transfer import TransferFunction

    vol = blob_volume()
    tf = TransferFunction.from_points([0.0, 0.4, 0.6, 1.0], [(0, 0, 0, 0), (1, 0.4, 0.1, 0), (1, 0.8, 0.3, 1),
                                                             (1, 1, 1, 1)])  # fmt: skip
    cam = LightFieldCamera(rows=5, cols=5, baseline=baseline, fov_deg=30.0, width=size, height=size, eye=(0, 0, 2.2))
    return vol, tf, cam


# ------------------------------------------------------------------ the raw error and its summary
def test_misplacement_error_is_the_colour_found_m_pixels_along_the_offset():
    colour = torch.zeros(3, 4, 8)
    colour[:, :, 4:] = 1.0  # a vertical edge between columns 3 and 4
    disp = torch.zeros(1, 4, 8)
    shifts = np.array([[1.0, 0.0]], np.float32)  # one view, one grid step to the right
    mis = np.zeros((1, 4, 8), np.float32)
    mis[0, :, 3] = 1.0  # the read at column 3, misplaced by one pixel
    mis[0, :, 0] = 1.0  # a misplaced read in a flat region costs nothing
    e = misplacement_error(colour, disp, shifts, mis, cap_px=8.0)
    # column 3: one pixel on lands on the other side of the edge (1), one pixel back stays dark (0): ½ (1 + 0)
    np.testing.assert_allclose(e[0, :, 3], 0.5, atol=1e-6)
    np.testing.assert_allclose(np.delete(e[0], 3, axis=1), 0.0, atol=1e-6)
    mis[0, :, 3] = 20.0  # capped: the same, since the edge is crossed either way
    np.testing.assert_allclose(misplacement_error(colour, disp, shifts, mis, cap_px=2.0)[0, :, 3], 0.5, atol=1e-6)


def test_summary_counts_recast_pixels_and_references_as_exact():
    cal = ErrorCalibration(name="t", scale={"single": 1.0}, floor=1e-4)
    raw = np.full((3, 2, 2), 1e-2, np.float32)
    raw[1] = 0.0  # the reference view
    p = summarise_prediction(raw, [1], None, "single", cal)
    assert p.per_view[1] is None and p.calibration == "t"
    np.testing.assert_allclose(p.per_view[0], 10 * math.log10(1 / (1e-2 + 1e-4)), rtol=1e-6)
    everything = np.ones((3, 2, 2), np.float32)
    assert summarise_prediction(raw, [1], everything, "single", cal).psnr == PSNR_CAP  # all re-cast: exact


def test_the_shipped_calibration_loads_and_names_itself():
    cal = load_calibration()
    assert cal.name != "uncalibrated", "lfnet/synthesis/calibration.json is missing from the package"
    assert set(cal.scale) >= {"single", "layers", "references", "probe_single"}
    assert all(v > 0 for v in cal.scale.values()) and cal.floor > 0


# ------------------------------------------------------------------ the prediction of a synthesis
def test_every_synthesis_predicts_its_error_and_a_wider_baseline_predicts_worse():
    out = {}
    for baseline in (0.01, 0.06):
        vol, tf, cam = _blob_scene(baseline)
        res = synthesise(vol, tf, cam)
        truth = render(vol, tf, cam, views="all", heuristics=()).rgb
        measured = lightfield_scores(res.lightfield, truth, cam.reference_view)["psnr"]["mean"]
        p = res.predicted
        assert len(p.per_view) == cam.n_views and p.per_view[cam.reference_view] is None
        assert math.isfinite(p.psnr) and p.psnr < PSNR_CAP
        out[baseline] = (p.psnr, measured)
    assert out[0.06][0] < out[0.01][0] and out[0.06][1] < out[0.01][1]
    # nothing predicted when asked not to; then the front is not tracked either
    vol, tf, cam = _blob_scene()
    assert synthesise(vol, tf, cam, predict=False).predicted is None


def test_several_references_and_recasting_predict_better_than_one_reference():
    vol, tf, cam = _blob_scene(0.06)
    one = synthesise(vol, tf, cam).predicted.psnr
    assert synthesise(vol, tf, cam, references=4).predicted.psnr > one
    assert synthesise(vol, tf, cam, recast=0.2).predicted.psnr > one
    full = synthesise(vol, tf, cam, recast=1.0).predicted
    assert full.psnr == PSNR_CAP  # every view ray-cast


def test_lfnet_synth_records_the_prediction_beside_the_measurement(tmp_path):
    summary = synth(compose("synth", [*TINY, f"out={tmp_path}", "exact=true", "gif=false"]))
    timings = json.loads((tmp_path / "timings.json").read_text())
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(timings["predicted"]) >= {"psnr", "per_view", "calibration"}
    assert metrics["predicted"]["psnr"] == timings["predicted"]["psnr"]
    assert metrics["predicted"]["measured_psnr"] == pytest.approx(metrics["psnr"]["mean"])
    assert metrics["predicted"]["error_db"] == pytest.approx(timings["predicted"]["psnr"] - metrics["psnr"]["mean"])
    assert "predicted" in summary["timings"]


# ------------------------------------------------------------------ layers=auto
def test_auto_layers_keep_one_on_an_opaque_surface_and_more_behind_a_veil():
    vol, tf, cam = _blob_scene()  # an opaque ball
    s = SynthesisSettings()
    assert probe_scene(vol, tf, cam, s, "cpu").layers == 1
    res = synthesise(vol, tf, cam, layers="auto")
    assert res.layers is None  # one layer: the single-depth synthesis
    vol, tf = slab_scene(front_alpha=0.3)  # a semi-transparent slab in front of another, pixels apart
    cam = slab_camera(64, baseline=0.12)
    probe = probe_scene(vol, tf, cam, s, "cpu")
    assert probe.layers >= 2 and probe.shares[1] >= 0.05
    assert synthesise(vol, tf, cam, layers="auto").layers.max_layers == probe.layers


def test_auto_layer_count_counts_only_separated_colour():
    from lfnet.render import LayerSettings

    vol, tf = slab_scene(front_alpha=0.3)
    cam = slab_camera(32, baseline=0.12)
    cast = render(vol, tf, cam, views="reference", heuristics=("two_layer",), layers=LayerSettings(max_layers=4))
    from lfnet.synthesis.disparity import zbuffer_to_disparity

    d = zbuffer_to_disparity(cast.depth["two_layer"][0], cam).float()
    k, shares = auto_layer_count(cast.layers, d, cam, tolerance_px=0.25)
    assert k >= 2 and shares[0] == 0.0  # the first layer is never "behind"
    k_far, _ = auto_layer_count(cast.layers, d, cam, tolerance_px=1e6)  # nothing is that far apart
    assert k_far == 1


def test_bad_layers_values():
    assert parse_layers("auto") == "auto" and parse_layers("3") == 3
    for bad in (0, 9, "two", 1.5, True):
        with pytest.raises(ValueError, match="layers must be an integer in \\[1, 8\\] or 'auto'"):
            parse_layers(bad)


# ------------------------------------------------------------------ the planner
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"target_psnr": 35, "budget_ms": 100}, "not both"),
        ({"target_psnr": -3}, "target_psnr must be a positive number"),
        ({"budget_ms": "fast"}, "budget_ms must be a positive number"),
        ({"budget_ms": float("nan")}, "budget_ms must be a positive number"),
        ({"target_psnr": 0}, "target_psnr must be a positive number"),
    ],
)
def test_bad_targets_fail_in_one_line(kw, match):
    with pytest.raises(ValueError, match=match) as err:
        SynthesisSettings(**kw)
    assert "\n" not in str(err.value)


def test_parse_target_reads_units():
    assert parse_target("35dB") == ("psnr", 35.0) and parse_target(budget_ms="250 ms") == ("budget", 250.0)


def test_a_target_picks_the_fastest_candidate_predicted_to_reach_it():
    vol, tf, cam = _blob_scene(0.06)
    res = synthesise(vol, tf, cam, target_psnr=30)
    plan = res.plan
    assert set(plan) >= {"target", "candidates", "chosen", "why"} and plan["target"] == {"psnr": 30.0}
    ok = [c for c in plan["candidates"] if c["predicted_psnr"] >= 30]
    assert ok and plan["chosen"]["predicted_ms"] == min(c["predicted_ms"] for c in ok)
    assert {"references", "layers", "recast", "predicted_ms", "predicted_psnr"} <= set(plan["chosen"])
    chosen = plan["chosen"]
    assert len(res.reference_views) == chosen["references"]
    assert res.recast_fraction == pytest.approx(chosen["recast"], abs=1e-3)


def test_a_budget_picks_the_best_candidate_within_it_and_warns_when_none_fits():
    vol, tf, cam = _blob_scene(0.06)
    plan = synthesise(vol, tf, cam, budget_ms=1e5).plan  # everything fits
    assert plan["chosen"]["predicted_psnr"] == max(c["predicted_psnr"] for c in plan["candidates"])
    assert plan["warnings"] == []
    with pytest.warns(UserWarning, match="no candidate is predicted to fit 0.001 ms; chose the fastest"):
        tight = synthesise(vol, tf, cam, budget_ms=0.001).plan
    assert tight["chosen"]["predicted_ms"] == min(c["predicted_ms"] for c in tight["candidates"])
    assert tight["warnings"] and tight["why"] == tight["warnings"][0]


def test_an_unreachable_target_warns_and_takes_the_best_predicted():
    vol, tf, cam = _blob_scene(0.06)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plan = synthesise(vol, tf, cam, target_psnr=PSNR_CAP + 10).plan
    assert any("no candidate is predicted to reach" in str(w.message) for w in caught)
    assert plan["chosen"]["predicted_psnr"] == max(c["predicted_psnr"] for c in plan["candidates"])


def test_candidates_respect_what_the_user_pinned():
    cands = candidate_settings((8, 8), 2, {"references": 4})
    assert {c["references"] for c in cands} == {4} and {c["layers"] for c in cands} == {1, 2}
    assert {c["recast"] for c in cands} == set(PLAN_RECAST)
    assert all(c["references"] <= 16 for c in candidate_settings((8, 8), 1))


def test_lfnet_synth_writes_the_plan(tmp_path):
    synth(compose("synth", [*TINY, f"out={tmp_path}", "gif=false", "budget_ms=5000"]))
    plan = json.loads((tmp_path / "timings.json").read_text())["plan"]
    assert plan["target"] == {"budget_ms": 5000.0} and plan["candidates"] and plan["why"]


def test_eval_plan_methods_parse():
    m = parse_method("plan:35dB+threshold")
    assert (m.kind, m.target_psnr, m.budget_ms, m.heuristic, m.needs_scene) == ("plan", 35.0, None, "threshold", True)
    assert parse_method("plan:300ms").budget_ms == 300.0
    for bad, match in (("plan:35", "a plan is plan:PdB"), ("plan:-1dB", "positive"), ("plan:3ms+refs2", "cannot read")):
        with pytest.raises(ValueError, match=match):
            parse_method(bad)


def test_view_offsets_of_virtual_views_stay_on_the_grid():
    from lfnet.synthesis.planner import _virtual_views
    from lfnet.synthesis.references import place_references

    for n in (1, 2, 4, 6, 9):
        views = place_references((8, 8), n).views
        virt = _virtual_views((8, 8), views)
        assert virt.min() >= 0 and virt.max() < 64
        assert all(virt[v] == 36 for v in views)  # a reference maps to the centre: no offset
    off = view_offsets((8, 8), None).numpy()
    assert np.abs(off[_virtual_views((8, 8), place_references((8, 8), 4).views)]).max() <= 2
