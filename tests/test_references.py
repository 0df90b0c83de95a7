"""Several reference views (lfnet.synthesis.references, .blend, .multi_reference) and the settings object
(lfnet.synthesis.settings)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.render import RenderSettings, render
from lfnet.synthesis.disparity import zbuffer_to_disparity
from lfnet.synthesis.pipeline import synthesise
from lfnet.synthesis.references import auto_references, max_distance, nearest_references, place_references
from lfnet.synthesis.settings import SynthesisSettings, parse_references
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

D = 48  # plate volume edge: array axis 0 is world z, towards the eye at +z
FRONT_Z = 32


def plates() -> tuple[Volume, TransferFunction]:
    """An opaque red square (array z ≈ 32) in front of an opaque striped green plate (z ≈ 10): a wide baseline
    disoccludes a band of the back plate beside the square in every view but the reference."""
    a = np.zeros((D, D, D), np.float32)
    a[9:12] = 0.85
    a[9:12, :, ::6] = 0.95  # stripes: the back plate has contrast, so a misplaced read is an error
    a[FRONT_Z - 1 : FRONT_Z + 2, 12:36, 12:36] = 0.55
    tf = TransferFunction.from_points(
        [0.0, 0.4, 0.45, 0.6, 0.8, 0.85, 0.95, 1.0],
        [(0, 0, 0, 0), (0, 0, 0, 0), (1, 0, 0, 1), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0.4, 0, 1), (0.2, 1, 0.2, 1),
         (0, 0, 0, 0)],
    )  # fmt: skip
    return Volume(a, name="plates"), tf


def line_camera(cols: int = 7, baseline: float = 0.15, size: int = 48) -> LightFieldCamera:
    return LightFieldCamera(rows=1, cols=cols, baseline=baseline, width=size, height=size)


ST = RenderSettings(early_termination=None)


# ---------------------------------------------------------------------------------------------------- placement
def test_placement_minimises_the_largest_distance_to_a_reference():
    assert place_references((1, 48), 1).views == (24,)
    assert place_references((1, 48), 4).views == (6, 18, 30, 42)
    assert place_references((8, 8), 4).layout == (2, 2)
    # no other choice of 4 columns on a line of 48 has a smaller largest distance than 6
    assert max_distance((1, 48), (1, 4)) == 6.0
    for n in (2, 3, 6, 8):
        plan = place_references((1, 48), n)
        d = np.abs(np.arange(48)[:, None] - np.array(plan.views)[None]).min(axis=1).max()
        assert d == int(np.ceil((48 / n - 1) / 2)), (n, plan.views)  # the best any n positions can do


def test_nearest_references_are_two_on_a_line_and_up_to_four_on_a_grid():
    pairs = nearest_references((1, 7), (1, 5))
    assert pairs[1] == [(0, 0.0)] and pairs[5] == [(1, 0.0)]
    assert [r for r, _ in pairs[3]] == [0, 1]
    grid = nearest_references((8, 8), place_references((8, 8), 4).views)
    assert max(len(p) for p in grid) == 4 and all(1 <= len(p) <= 4 for p in grid)


@pytest.mark.parametrize("bad", [0, -1, 2.5, "two", "1.5", True])
def test_bad_reference_counts_fail_in_one_line(bad):
    with pytest.raises(ValueError, match="references must be") as exc:
        parse_references(bad)
    assert "\n" not in str(exc.value)


def test_more_references_than_views_or_a_count_that_does_not_tile_fail_in_one_line():
    with pytest.raises(ValueError, match="more than the 1x7 grid's 7 views"):
        place_references((1, 7), 8)
    with pytest.raises(ValueError, match="does not tile the 2x2 grid"):
        place_references((2, 2), 3)
    vol, tf = plates()
    with pytest.raises(ValueError, match="more than"):
        synthesise(vol, tf, line_camera(), references=9)


def test_auto_keeps_one_reference_on_a_narrow_grid_and_takes_more_on_a_wide_sweep():
    vol, tf = plates()
    narrow = synthesise(vol, tf, line_camera(cols=3, baseline=0.005), references="auto", settings=ST)
    assert narrow.references["count"] == 1 and narrow.references["rule"]["mode"] == "auto"
    wide = synthesise(vol, tf, line_camera(cols=15, baseline=0.08), references="auto", settings=ST)
    rule = wide.references["rule"]
    assert wide.references["count"] > 1
    assert rule["misplacement_px_one"] > rule["bound_px"] >= rule["misplacement_px"]
    # the rule's spread is the two plates' disparity gap, at full resolution
    cam = line_camera(cols=15, baseline=0.08)
    gap = _plate_disparity(FRONT_Z + 1.5, cam) - _plate_disparity(11.5, cam)
    assert rule["spread_px"] == pytest.approx(gap, rel=0.15)


def _plate_disparity(k: float, cam: LightFieldCamera) -> float:
    """The analytic disparity (pixels per grid step, as the views are sheared) of array depth ``k``: world
    z = k/(D−1) − 0.5, the default eye at z = 2.2 looking down −z."""
    z = 2.2 - (k / (D - 1) - 0.5)
    return float(zbuffer_to_disparity(torch.tensor(float(cam.eye_to_zbuffer(z))), cam))


# ---------------------------------------------------------------------------------------------------- synthesis
def test_references_1_is_todays_synthesis_bit_for_bit():
    vol, tf = plates()
    cam = line_camera()
    old = synthesise(vol, tf, cam, "two_layer", settings=ST, recast=0.1)
    via_settings = synthesise(vol, tf, cam, settings=SynthesisSettings(render=ST, recast=0.1, references=1))
    assert torch.equal(old.lightfield, via_settings.lightfield)
    assert torch.equal(old.recast_pixels, via_settings.recast_pixels)
    assert old.references == {
        "count": 1,
        "views": [3],
        "layout": [1, 1],
        "rule": {"mode": "fixed", "max_distance": None},
    }


def test_keywords_beside_a_settings_object_replace_its_fields():
    vol, tf = plates()
    cam = line_camera()
    base = SynthesisSettings(render=ST, references=2)
    a = synthesise(vol, tf, cam, settings=base, references=1)
    b = synthesise(vol, tf, cam, settings=ST)
    assert torch.equal(a.lightfield, b.lightfield)
    with pytest.raises(TypeError, match="unknown synthesis option"):
        synthesise(vol, tf, cam, settings=base, referneces=2)


@pytest.mark.parametrize("layers", [1, 2])
def test_every_reference_view_is_exact(layers):
    vol, tf = plates()
    cam = LightFieldCamera(rows=3, cols=3, baseline=0.05, width=32, height=32)
    res = synthesise(vol, tf, cam, settings=ST, references=2, layers=layers)
    assert len(res.reference_views) == 2
    truth = render(vol, tf, cam, views=list(res.reference_views), settings=ST).rgb
    for k, v in enumerate(res.reference_views):
        assert torch.equal(res.lightfield[v], truth[k])


def psnr(lf: torch.Tensor, truth: torch.Tensor) -> float:
    from lfnet.metrics import lightfield_scores

    return lightfield_scores(lf, truth, reference_view=3)["psnr"]["mean"]


def test_two_references_fill_each_others_disocclusion_at_the_analytic_positions():
    vol, tf = plates()
    cam = line_camera()
    truth = render(vol, tf, cam, views="all", settings=ST, heuristics=()).rgb
    one = synthesise(vol, tf, cam, settings=ST, heuristic="first_hit")
    two = synthesise(vol, tf, cam, settings=ST, heuristic="first_hit", references=2)
    assert two.reference_views == (1, 5)
    # each reference's depth of the square's face is the analytic one
    d = _plate_disparity(FRONT_Z + 1.5, cam)
    for k, view in enumerate(two.reference_views):
        rgb = two.reference_render.rgb[k]
        face = (rgb[0] > 0.5) & (rgb[1] < 0.2)
        face = face & torch.roll(face, 1, 1) & torch.roll(face, -1, 1)  # not its edge pixels
        disp = zbuffer_to_disparity(two.reference_render.depth["first_hit"][k, 0], cam)
        assert int(face.sum()) > 30 and float((disp[face] - d).abs().max()) < 0.1, view
    err1 = (one.lightfield - truth).abs().amax(dim=1)  # [V, H, W]
    err2 = (two.lightfield - truth).abs().amax(dim=1)
    band = err1 > 0.2  # where the centre reference misses: beside and along the square's edges
    for v in (0, 6):  # one step from a reference, which sees most of what the centre one could not
        ok = band[v] & (two.blend_score[v] < 1)
        assert int(band[v].sum()) >= 40 and int(ok.sum()) >= 0.6 * int(band[v].sum()), v
        assert float(err2[v][ok].mean()) < 0.03, v
    # what the blend calls reliable is right; what it does not is what re-casting then takes
    for v in range(cam.n_views):
        reliable = two.blend_score[v] < 1
        assert float(err2[v][reliable].max()) < 0.2, v
    assert psnr(two.lightfield, truth) > psnr(one.lightfield, truth) + 3.0
    refined = synthesise(vol, tf, cam, settings=ST, heuristic="first_hit", references=2, recast="auto")
    assert psnr(refined.lightfield, truth) > psnr(one.lightfield, truth) + 10.0


def test_recasting_ranks_the_blend_and_never_recasts_a_reference_view():
    vol, tf = plates()
    cam = line_camera()
    res = synthesise(vol, tf, cam, settings=ST, references=2, recast=0.05)
    hw = cam.height * cam.width
    views = set((res.recast_pixels // hw).tolist())
    assert res.recast_pixels.numel() > 0 and not views & set(res.reference_views)
    assert res.blend_score is not None and float(res.blend_score[1].abs().max()) == 0.0
    full = synthesise(vol, tf, cam, settings=ST, references=2, recast=1.0)
    truth = render(vol, tf, cam, views="all", settings=ST).rgb
    assert torch.allclose(full.lightfield, truth, atol=1e-6)


def test_a_cnn_on_several_references_leaves_the_references_and_the_recast_pixels_exact():
    """The residual stage (lfnet.synthesis.residual.add_residual) is shared with the single-reference path."""
    from lfnet.learn.models import AngularEDSR

    vol, tf = plates()
    cam = line_camera(size=32)
    torch.manual_seed(0)
    net = AngularEDSR(grid=cam.grid)
    for p in net.parameters():  # an untrained network that changes every pixel
        torch.nn.init.normal_(p, std=0.3)
    res = synthesise(vol, tf, cam, settings=ST, references=2, recast=0.1, model=net)
    truth = render(vol, tf, cam, views="all", settings=ST).rgb
    assert res.timings["cnn"] > 0 and not torch.allclose(res.lightfield, res.warped)
    for v in res.reference_views:
        assert torch.equal(res.lightfield[v], truth[v])
    pixels = res.lightfield.reshape(cam.n_views, 3, -1).permute(0, 2, 1).reshape(-1, 3)[res.recast_pixels]
    want = truth.reshape(cam.n_views, 3, -1).permute(0, 2, 1).reshape(-1, 3)[res.recast_pixels]
    assert res.recast_pixels.numel() > 0
    torch.testing.assert_close(pixels, want, atol=1e-6, rtol=0)


def test_timings_record_the_references(tmp_path):
    from lfnet.synth import run_synthesis

    cfg = {"volume": {"phantom": {"_target_": "data_gen.phantoms.head"}, "seed": 0, "shape": [24, 24, 24]},
           "camera": {"rows": 3, "cols": 3, "width": 16, "height": 16}, "render": {}, "tf": {},
           "references": 2, "recast": 0.05, "gif": False, "out": str(tmp_path)}  # fmt: skip
    run_synthesis(cfg)
    t = json.loads((tmp_path / "timings.json").read_text())
    assert t["references"]["count"] == 2 and len(t["references"]["views"]) == 2
    assert set(t["references"]["ms"]) == {"warp", "score", "blend"}
    assert (tmp_path / "recast_mask.png").is_file()


def test_auto_rule_numbers():
    plan = auto_references((8, 8), 0.3)
    assert plan.count == 1 and plan.rule["misplacement_px"] == pytest.approx(0.3 * max_distance((8, 8), (1, 1)))
    capped = auto_references((4, 4), 100.0)
    assert capped.rule["capped"] and capped.count <= 4


# ---------------------------------------------------------------------------------------------------- commands
def test_sweep_has_a_references_axis(tmp_path):
    from lfnet.config.hydra import compose
    from lfnet.evaluation.sweep import run_sweep

    sweep = compose("eval", ["speed_accuracy=fast"]).speed_accuracy
    sweep.scenes[0].volume.shape = [24, 24, 24]
    sweep.base.size, sweep.raycast.step_voxels, sweep.oracle = 16, [0.5], []
    sweep.axes = {"references": [2]}
    sweep.extra = [{"baseline": 4, "references": 4}]
    res = run_sweep(sweep, tmp_path, log=lambda *a: None)
    by = {p["label"]: p for p in res["points"]}
    assert {"base", "2 references"} <= set(by) and by["2 references"]["references"] == 2
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert "references" in header
    assert any(r.split(",")[header.index("references")] == "4" for r in rows[1:])


@pytest.mark.parametrize("command", ["synth", "serve", "bench"])
def test_every_command_builds_the_settings_from_the_synthesis_group(command):
    from lfnet.config.hydra import compose
    from lfnet.config.scene import build_synthesis

    cfg = compose(command, ["references=auto", "recast=0.05", "layers=2", "reliability.hole_px=4"])
    s = build_synthesis(cfg)
    assert (s.references, s.recast, s.layers, s.reliability.hole_px) == ("auto", 0.05, 2, 4.0)
    assert s.layer_settings().max_layers == 2
    with pytest.raises(ValueError, match="references must be"):
        build_synthesis(compose(command, ["references=0"]))
