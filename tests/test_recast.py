"""Selective exact re-casting end to end: ray subsets equal the full render, the knob's ends, the mask on an
analytic scene, and the command's outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from PIL import Image

from lfnet.camera import LightFieldCamera
from lfnet.cli.synth import synth
from lfnet.config.hydra import compose
from lfnet.render import render, render_rays
from lfnet.render.settings import Shading
from lfnet.synthesis.pipeline import synthesise
from lfnet.synthesis.recast import oracle_pixels
from lfnet.synthesis.reliability import ReliabilitySettings, reliability_score
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

from .conftest import smooth_random_volume

BACKENDS = ["numba", "torch"]


@pytest.fixture
def scene(peaked_tf, small_camera):
    return smooth_random_volume(), peaked_tf, small_camera


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("settings", [{}, {"shading": Shading(), "early_termination": 0.9}, {"jitter": True}])
def test_recast_rays_equal_the_full_render(scene, backend, settings):
    vol, tf, cam = scene
    full = render(vol, tf, cam, views="all", heuristics=(), backend=backend, **settings)
    g = torch.Generator().manual_seed(1)
    flat = torch.randperm(cam.n_views * cam.height * cam.width, generator=g)[:57]
    sub = render_rays(vol, tf, cam, flat, backend=backend, **settings)
    expect = full.rgb.reshape(cam.n_views, 3, -1).permute(0, 2, 1).reshape(-1, 3)[flat]
    assert sub.rgb.shape == (57, 3) and sub.alpha.shape == (57,)
    torch.testing.assert_close(sub.rgb, expect, atol=1e-6, rtol=0)
    torch.testing.assert_close(sub.alpha, full.alpha.reshape(-1)[flat], atol=1e-6, rtol=0)


@pytest.mark.parametrize("tile", [0, 2, 3])
def test_ray_subsets_do_the_full_renders_work_in_any_tile_order(scene, tile):
    """Same pixels and the same samples and brick checks per ray as the full render, whatever the marching order
    (the cost model compares a subset's time with the same rays' share of the full render)."""
    vol, tf, cam = scene
    full = render(vol, tf, cam, views="all", heuristics=(), backend="numba", shading=Shading())
    flat = torch.randperm(cam.n_views * cam.height * cam.width, generator=torch.Generator().manual_seed(2))[:91]
    sub = render_rays(vol, tf, cam, flat, backend="numba", tile=tile, shading=Shading())
    expect = full.rgb.reshape(cam.n_views, 3, -1).permute(0, 2, 1).reshape(-1, 3)[flat]
    torch.testing.assert_close(sub.rgb, expect, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(sub.samples, full.work["samples"][flat.numpy()])
    np.testing.assert_array_equal(sub.bricks, full.work["bricks"][flat.numpy()])
    assert full.work["samples"].sum() > 0 and full.work["bricks"].sum() > 0


def test_tile_order_groups_by_view_then_tile():
    from lfnet.render.numba_marcher import tile_order

    # 2 views of 4×4, tiles of 2: view 1's pixels after view 0's, tile by tile
    pix = np.array([16 + 0, 5, 2, 0, 1, 4, 16 + 15])
    order = pix[tile_order(pix, 4, 4, 2)]
    assert order.tolist() == [0, 1, 4, 5, 2, 16, 31]


def test_render_rays_rejects_bad_indices(scene):
    vol, tf, cam = scene
    with pytest.raises(ValueError, match="ray indices"):
        render_rays(vol, tf, cam, torch.tensor([cam.n_views * cam.height * cam.width]))


def test_recast_zero_is_todays_synthesis_and_one_is_the_full_render(scene):
    vol, tf, cam = scene
    plain = synthesise(vol, tf, cam)
    zero = synthesise(vol, tf, cam, recast=0)
    assert torch.equal(plain.lightfield, zero.lightfield) and zero.recast_fraction == 0.0
    assert zero.timings["recast"] == 0.0
    every = synthesise(vol, tf, cam, recast=1.0)
    truth = render(vol, tf, cam, views="all", heuristics=()).rgb
    torch.testing.assert_close(every.lightfield, truth, atol=1e-6, rtol=0)
    assert every.recast_fraction == 1.0 and every.timings["recast"] > 0


def test_bad_recast_values_fail_in_one_line(scene):
    vol, tf, cam = scene
    for bad in (-0.1, 1.5, "sometimes"):
        with pytest.raises(ValueError, match=r"recast must be 0 \(off\), a fraction of the non-reference pixels"):
            synthesise(vol, tf, cam, recast=bad)


def _plane_scene():
    """A far textured square (a slab at the back of the box) half covered by a near opaque square (at the front);
    black around both, so the only errors of the warp are where the near edge uncovers the far texture."""
    n = 48
    data = np.zeros((n, n, n), np.float32)
    yy, xx = np.mgrid[0:n, 0:n]
    inside = (yy >= 8) & (yy < 40) & (xx >= 8) & (xx < 40)
    data[4:7] = np.where(inside, 0.5 + 0.3 * np.sin(xx / 1.5) * np.cos(yy / 2.0), 0.0)[None]  # far: z at the back
    data[40:43, 8:40, 8:24] = 1.0  # near: covers the left half of the far square
    vol = Volume(data)
    tf = TransferFunction.from_points([0.0, 0.15, 0.2, 0.85, 0.9, 1.0],
                                      [(0, 0, 0, 0), (0, 0, 0, 0), (0.2, 0.6, 1.0, 1.0), (1.0, 0.9, 0.2, 1.0),
                                       (1.0, 0.2, 0.2, 1.0), (1.0, 0.2, 0.2, 1.0)])  # fmt: skip
    cam = LightFieldCamera.looking_at_volume(rows=1, cols=5, baseline=0.04, fov_deg=30.0, width=48, height=40,
                                             distance=1.6)  # fmt: skip
    return vol, tf, cam


def test_the_mask_flags_the_disoccluded_band_and_ranks_it_first():
    vol, tf, cam = _plane_scene()
    res = synthesise(vol, tf, cam, heuristic="first_hit")
    truth = render(vol, tf, cam, views="all", heuristics=()).rgb
    err = (res.lightfield - truth).pow(2).sum(1)  # [V, H, W]
    # the band the near square's right edge uncovers in the views to the right (Δcol = +1, +2): the warp shows
    # the near square stretched where the far texture belongs
    band = torch.zeros_like(err, dtype=torch.bool)
    band[3:, :, 15:26] = err[3:, :, 15:26] > 0.01
    assert band.sum() > 40
    alpha = render(vol, tf, cam, views="reference", heuristics=()).alpha[0]
    score = reliability_score(res.disparity, cam.grid, alpha=alpha, colour=res.reference)
    assert bool((score[band] >= 1.0).all())  # every one is flagged ...
    order = torch.argsort(score.reshape(-1), descending=True)
    rank = torch.empty_like(order)
    rank[order] = torch.arange(order.numel())
    assert int(rank[band.reshape(-1)].max()) < 0.1 * order.numel()  # ... and ranks in the top tenth
    # the gather score (what ranks a budget) puts the band's error in its top tenth too: nearly all of it (the
    # band's faintest pixels, 1 % of its error, rank lower, below pixels its relocation term finds elsewhere)
    gather = reliability_score(res.disparity, cam.grid, alpha=alpha, colour=res.reference,
                               settings=ReliabilitySettings(method="gather"))  # fmt: skip
    top = torch.zeros(gather.numel(), dtype=torch.bool)
    top[torch.argsort(gather.reshape(-1), descending=True)[: gather.numel() // 10]] = True
    assert float(err[band & top.reshape(gather.shape)].sum()) > 0.95 * float(err[band].sum())
    fixed = synthesise(vol, tf, cam, heuristic="first_hit", recast="auto")
    assert fixed.recast_fraction < 0.15
    assert (fixed.lightfield - truth).pow(2).sum() < 0.2 * err.sum()  # most of the error is gone


def test_oracle_bounds_the_mask(scene):
    vol, tf, cam = scene
    truth = render(vol, tf, cam, views="all", heuristics=()).rgb
    warp = synthesise(vol, tf, cam)
    flat = oracle_pixels(warp.lightfield, truth, 0.05, cam.reference_view)
    mask = synthesise(vol, tf, cam, recast=0.05)
    assert flat.numel() == mask.recast_pixels.numel()
    oracle = warp.lightfield.clone().reshape(cam.n_views, 3, -1)
    v, p = flat // (cam.height * cam.width), flat % (cam.height * cam.width)
    oracle[v, :, p] = truth.reshape(cam.n_views, 3, -1)[v, :, p]
    e_oracle = (oracle.reshape_as(truth) - truth).pow(2).sum()
    e_mask = (mask.lightfield - truth).pow(2).sum()
    e_warp = (warp.lightfield - truth).pow(2).sum()
    assert e_oracle <= e_mask + 1e-9 and e_mask < e_warp


def test_a_cnn_leaves_recast_pixels_untouched(scene):
    from lfnet.learn.models import AngularEDSR

    vol, tf, cam = scene
    torch.manual_seed(0)
    net = AngularEDSR(grid=cam.grid)
    for p in net.parameters():  # make the untrained network change every pixel
        torch.nn.init.normal_(p, std=0.3)
    res = synthesise(vol, tf, cam, model=net, recast=0.2)
    truth = render(vol, tf, cam, views="all", heuristics=()).rgb
    flat = res.recast_pixels
    got = res.lightfield.reshape(cam.n_views, 3, -1).permute(0, 2, 1).reshape(-1, 3)[flat]
    want = truth.reshape(cam.n_views, 3, -1).permute(0, 2, 1).reshape(-1, 3)[flat]
    torch.testing.assert_close(got, want, atol=1e-6, rtol=0)
    assert not torch.allclose(res.lightfield, res.warped)


def test_lfnet_synth_recast_outputs(tmp_path):
    cfg = compose("synth", ["volume.shape=[24,24,24]", "camera.width=24", "camera.height=20", "camera.rows=3",
                            "camera.cols=3", f"out={tmp_path}", "exact=true", "recast=0.1", "gif=false"])  # fmt: skip
    synth(cfg)
    t = json.loads((tmp_path / "timings.json").read_text())
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert t["recast"] > 0 and t["recast_fraction"] == pytest.approx(0.1, abs=1 / (8 * 24 * 20))
    assert m["recast_fraction"] == t["recast_fraction"]
    assert Image.open(tmp_path / "recast_mask.png").size == (3 * 24 + 2 * 2, 3 * 20 + 2 * 2)


def test_lfnet_synth_rejects_a_bad_recast_before_work(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", "from lfnet.cli.synth import main; main()", "recast=sometimes",
                           f"out={tmp_path}"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: recast must be 0 (off)")


def test_sweep_draws_the_recast_and_oracle_curves(tmp_path):
    from lfnet.evaluation.sweep import run_sweep

    sweep = compose("eval", ["speed_accuracy=fast"]).speed_accuracy
    sweep.scenes[0].volume.shape = [24, 24, 24]
    sweep.base.size, sweep.axes, sweep.raycast.step_voxels = 16, {"recast": [0.05, 1.0, "auto"]}, [0.5]
    sweep.extra = []  # only the points this test names
    sweep.oracle = [0.05]
    sweep.planner = {}  # only the points this test names
    res = run_sweep(sweep, tmp_path, log=lambda *a: None)
    by = {p["label"]: p for p in res["points"]}
    assert set(by) == {"base", "re-cast 5 %", "re-cast 100 %", "re-cast auto", "oracle re-cast 5 %",
                       "ray-cast all, step 0.5 vox"}  # fmt: skip
    # the oracle at a budget bounds the mask at the same budget; re-casting everything is the exact light field
    assert by["oracle re-cast 5 %"]["psnr"] >= by["re-cast 5 %"]["psnr"] >= by["base"]["psnr"]
    assert by["re-cast 100 %"]["psnr"] == pytest.approx(by["ray-cast all, step 0.5 vox"]["psnr"], abs=1e-3)
    oracle_index = res["points"].index(by["oracle re-cast 5 %"])
    assert oracle_index not in res["pareto_front"]  # it uses the truth: never a configuration to pick
    assert (tmp_path / "figures" / "speed_accuracy.png").stat().st_size > 0


def test_budget_selection_is_the_top_k_even_with_many_zero_scores():
    """Mostly-zero scores (flat areas) take the fast path; the choice is still the k highest."""
    from lfnet.synthesis.recast import select_pixels

    g = torch.Generator().manual_seed(0)
    score = torch.zeros(5, 16, 16)
    hot = torch.randperm(score.numel(), generator=g)[:100]
    score.view(-1)[hot] = torch.rand(100, generator=g) + 0.01
    for recast in (0.01, 0.1, 0.5):  # fewer, more than the positive scores
        flat = select_pixels(score, recast, reference_view=2)
        k = round(recast * 4 * 256)
        assert flat.numel() == k and not ((flat // 256) == 2).any()
        chosen = score.view(-1)[flat]
        rest = score.view(-1).clone()
        rest[flat] = -1
        rest[2 * 256 : 3 * 256] = -1
        assert float(chosen.min()) >= float(rest.max())
