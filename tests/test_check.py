"""The check: the error of a light field estimated from sampled exact rays (issue 36; DESIGN §8).

The tests that would catch a wrong estimator: on scenes small enough that the exact light field is cheap, the
per-view MSE estimate is unbiased (its mean over many seeds within its standard error of the truth), the PSNR
estimate's mean sits within its spread of the truth, and its 95 % interval covers the truth in at least 90 % of the
seeds. Nothing is tuned on these scenes.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch

from lfnet.metrics import lightfield_scores
from lfnet.render import render
from lfnet.synthesis.check import MIN_RAYS, _allocate, check_light_field, estimate_views, parse_check_rays
from lfnet.synthesis.check_proposal import UNIFORM_SHARE, _block_ids, _fine_pick, build_proposal
from lfnet.synthesis.pipeline import synthesise
from lfnet.synthesis.settings import SynthesisSettings

from .test_planner import _blob_scene

SEEDS = 40


@pytest.fixture(scope="module")
def blob():
    vol, tf, cam = _blob_scene(baseline=0.05, size=32)
    res = synthesise(vol, tf, cam, check_rays=0)
    truth = render(vol, tf, cam, views="all", heuristics=()).rgb
    return vol, tf, cam, res, truth


def _per_view_mse(res, truth) -> np.ndarray:
    return (res.lightfield.cpu().double() - truth.double()).pow(2).mean(dim=(1, 2, 3)).numpy()


def _q_map(prop, cam, view: int, mask=None) -> np.ndarray:
    """The proposal's probability of every pixel of ``view`` (the mixture the draws follow)."""
    H, W = cam.height, cam.width
    pix = np.arange(H * W)
    block = _block_ids(H, W, prop.factor)
    by, bx = np.divmod(block, prop.blocks[1])
    frac, weight = np.zeros(H * W), np.zeros(H * W)
    m = mask if mask is not None else np.zeros((0, 0), bool)
    _fine_pick(prop.lf, prop.colour, prop.disp, prop.lo, prop.hi, prop.ref_of, prop.shifts, m, np.full(H * W, view),
               by, bx, prop.factor, np.zeros(H * W), np.zeros(H * W, bool), pix.copy(), frac, weight)  # fmt: skip
    q = UNIFORM_SHARE / prop.free[view].sum() + (1 - UNIFORM_SHARE) * prop.prob[view, block] * frac
    return np.where(m[view], 0.0, q) if mask is not None else q


def test_the_proposal_is_a_distribution_over_the_warped_pixels(blob):
    _vol, _tf, cam, res, _truth = blob
    V, H, W = cam.n_views, cam.height, cam.width
    mask = np.zeros((V, H * W), bool)
    mask[:, ::3] = True  # a third of every view re-cast
    prop = build_proposal(res, cam, mask, [cam.reference_view])
    assert prop.free[cam.reference_view].sum() == 0
    for v in (0, 7, 24):
        q = _q_map(prop, cam, v, mask)
        assert q.sum() == pytest.approx(1.0, abs=1e-9)
        assert (q[mask[v]] == 0).all() and (q[~mask[v]] > 0).all()


def test_the_view_mse_estimate_is_unbiased(blob):
    vol, tf, cam, res, truth = blob
    true = _per_view_mse(res, truth)
    free = [v for v in range(cam.n_views) if v != cam.reference_view]
    est = np.array([check_light_field(res, vol, tf, cam, 400, seed=s, half_width_db=0.0).view_mse for s in
                    range(SEEDS)])  # fmt: skip
    mean, se = est[:, free].mean(axis=0), est[:, free].std(axis=0, ddof=1) / np.sqrt(SEEDS)
    z = (mean - true[free]) / np.maximum(se, 1e-15)
    # every view within 4 standard errors, and together no drift: the mean z near 0
    assert np.abs(z).max() < 4.0 and abs(z.mean()) < 3.0 / np.sqrt(len(free)) + 0.35


def test_the_psnr_estimate_and_its_interval_hold_on_a_scene_it_was_never_tuned_on(blob):
    vol, tf, cam, res, truth = blob
    measured = lightfield_scores(res.lightfield.cpu(), truth, cam.reference_view)["psnr"]["mean"]
    checks = [check_light_field(res, vol, tf, cam, 600, seed=s) for s in range(SEEDS)]
    est = np.array([c.psnr for c in checks])
    covered = np.mean([c.low <= measured <= c.high for c in checks])
    assert abs(est.mean() - measured) <= max(2.0 * est.std(ddof=1), 0.1), (est.mean(), measured)
    assert covered >= 0.9
    assert all(c.method == "sampled" and 0 < c.rays <= 600 and c.batches >= 1 for c in checks)


def test_re_cast_pixels_and_the_references_are_never_drawn(blob):
    vol, tf, cam, _, _ = blob
    res = synthesise(vol, tf, cam, recast=0.3, check_rays=0)
    c = check_light_field(res, vol, tf, cam, 800, seed=1, half_width_db=0.0)
    assert not np.isin(c.flat, res.recast_pixels.numpy()).any()
    assert not np.isin(c.flat // (cam.height * cam.width), res.reference_views).any()
    assert c.rays == 800 and c.flat.size == 800


def test_a_light_field_with_no_warped_pixel_is_exact_and_says_so(blob):
    vol, tf, cam, _, _ = blob
    res = synthesise(vol, tf, cam, recast=1.0)
    assert res.check.method == "exact" and res.check.psnr is None and res.check.rays == 0
    assert "every view is ray-cast" in res.check.text()


def test_the_check_stops_once_its_interval_is_narrow_or_the_budget_is_spent(blob):
    vol, tf, cam, res, _ = blob
    wide = check_light_field(res, vol, tf, cam, 3000, seed=0, half_width_db=0.0)
    assert wide.rays == 3000  # never narrow enough for 0 dB: the whole budget
    narrow = check_light_field(res, vol, tf, cam, 3000, seed=0, half_width_db=5.0)
    assert narrow.rays == MIN_RAYS and narrow.half_width <= 5.0  # narrow at once: stops at the least it draws


def test_the_synthesis_carries_its_check_beside_its_prediction(blob):
    vol, tf, cam, _, _truth = blob
    res = synthesise(vol, tf, cam)
    d = res.check.to_dict()
    assert {"psnr", "low", "high", "confidence", "rays", "ms", "method", "per_view", "proposal"} <= set(d)
    assert d["confidence"] == 0.95 and d["low"] < d["psnr"] < d["high"]
    assert len(d["per_view"]) == cam.n_views and d["per_view"][cam.reference_view] is None
    json.dumps(d, allow_nan=False)
    assert "ms" not in res.timings and res.settings.check_rays > 0
    assert synthesise(vol, tf, cam, check_rays=0).check is None


@pytest.mark.parametrize("value", [-1, 1.5, "many", "-3", True])
def test_bad_check_rays_are_refused_in_one_line(value):
    with pytest.raises(ValueError, match="check_rays must be a non-negative integer") as e:
        SynthesisSettings(check_rays=value)
    assert "\n" not in str(e.value)
    assert parse_check_rays("1,536") == 1536


def test_estimate_views_and_allocation_are_plain_sums():
    view = np.array([0, 0, 2, 2, 2])
    terms = np.array([1.0, 3.0, 2.0, 2.0, 2.0])
    mu, var, _n = estimate_views(view, terms, 3)
    assert mu[0] == 2.0 and mu[2] == 2.0 and np.isnan(mu[1]) and var[2] == 0.0 and var[0] == pytest.approx(1.0)
    assert _allocate(10, np.array([1.0, 0.0, 3.0])).tolist() == [3, 0, 7]  # ties to the lowest view


def test_a_target_the_plan_misses_is_rechecked_and_said(blob):
    vol, tf, cam, _, _ = blob
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # four references and 1 % re-cast pinned: the rounds must re-cast more
        res = synthesise(vol, tf, cam, target_psnr=50.0, references=4, recast=0.01)
    plan = res.plan
    assert plan["rounds"] and all({"references", "layers", "recast", "check", "ms"} <= set(r) for r in plan["rounds"])
    assert len(plan["rounds"]) > 1  # short of the target: it re-cast more and checked again
    recasts = [r["recast"] for r in plan["rounds"]]
    assert recasts == sorted(recasts) and recasts[-1] > recasts[0]
    if plan["reached"]:
        assert res.check.psnr is None or res.check.psnr >= 50.0
    else:
        assert any("short of the 50 dB target" in str(w.message) for w in caught) and "short of" in plan["why"]
    assert res.recast_fraction == pytest.approx(plan["rounds"][-1]["recast"])


def test_an_easy_target_takes_one_round_and_teaches_the_next_plan(blob):
    from lfnet.synthesis import plan_rounds
    from lfnet.synthesis.plan_rounds import scene_key, scene_offset

    plan_rounds._MEMORY.clear()
    vol, tf, cam, _, _ = blob
    res = synthesise(vol, tf, cam, target_psnr=10.0)
    assert res.plan["offset_db"] == 0.0
    assert res.plan["reached"] is True and len(res.plan["rounds"]) == 1
    assert "above the target" in res.plan["why"]
    key = scene_key(vol, tf, cam, res.settings.replace(target_psnr=10.0))
    learned = scene_offset(key)
    measured, predicted = res.check.psnr, res.plan["chosen"]["predicted_psnr"]
    assert learned == pytest.approx(measured - predicted)
    again = synthesise(vol, tf, cam, target_psnr=10.0)
    assert again.plan["offset_db"] == pytest.approx(learned)


def test_a_budget_counts_the_check(blob):
    vol, tf, cam, _, _ = blob
    res = synthesise(vol, tf, cam, budget_ms=400.0)
    assert len(res.plan["rounds"]) == 1 and res.check is not None and "reached" not in res.plan


def test_the_check_uses_the_synthesis_own_render_settings(blob):
    from lfnet.render import RenderSettings

    vol, tf, cam, _, _ = blob
    coarse = RenderSettings(step=0.02)
    res = synthesise(vol, tf, cam, settings=coarse)
    truth = render(vol, tf, cam, views="all", heuristics=(), settings=coarse).rgb
    rgb = truth.reshape(cam.n_views, 3, -1)
    v, p = np.divmod(res.check.flat, cam.height * cam.width)
    torch.testing.assert_close(res.check.rgb, rgb[torch.from_numpy(v), :, torch.from_numpy(p)], rtol=0, atol=1e-6)
