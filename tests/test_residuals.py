"""Residual diagnostics on hand-built cases: perfect, collapsed, noise, harmful and absent residuals."""

from __future__ import annotations

import pytest
import torch

from lfnet.evaluation.residuals import residual_statistics, summarise_residuals


def case(seed=0):
    g = torch.Generator().manual_seed(seed)
    target = torch.rand(9, 3, 8, 8, generator=g) * 0.6 + 0.2
    warped = target + (torch.rand(target.shape, generator=g) - 0.5) * 0.2
    warped[4] = target[4]  # the reference view: exact, and excluded anyway
    return target, warped


def test_collapsed_residual_has_the_right_direction_and_a_large_best_scale():
    target, warped = case()
    out = warped + 0.1 * (target - warped)  # right direction, a tenth of the amplitude
    s = residual_statistics(out, warped, target, ref_view=4)
    assert s["amplitude"] == pytest.approx(0.1, rel=1e-6)
    assert s["correlation"] == pytest.approx(1.0, abs=1e-9)
    assert s["best_scale"] == pytest.approx(10.0, rel=1e-6)
    assert s["mse_gain"] == pytest.approx(1 - 0.9**2, rel=1e-6)  # error shrinks to 0.9 of itself
    assert s["scaled_gain"] == pytest.approx(1.0, rel=1e-6)


def test_noise_residual_is_uncorrelated_and_no_scale_helps():
    target, warped = case()
    noise = (torch.rand(target.shape, generator=torch.Generator().manual_seed(7)) - 0.5) * 0.02
    s = residual_statistics(warped + noise, warped, target, ref_view=4)
    assert abs(s["correlation"]) < 0.05 and s["scaled_gain"] < 0.01
    assert s["mse_gain"] < 0  # adding noise only hurts


def test_harmful_residual_and_no_residual():
    target, warped = case()
    worse = residual_statistics(warped - 0.5 * (target - warped), warped, target, ref_view=4)
    assert worse["correlation"] == pytest.approx(-1.0, abs=1e-9) and worse["mse_gain"] == pytest.approx(1 - 1.5**2)
    none = residual_statistics(warped, warped, target, ref_view=4)
    assert (
        none["added_abs"] == 0
        and none["mse_gain"] == pytest.approx(0, abs=1e-12)
        and none["correlation"] == 0
        and none["best_scale"] == 0
    )


def test_reference_view_is_excluded_and_shapes_are_checked():
    target, warped = case()
    out = warped.clone()
    out[4] += 0.3  # a change on the reference view only: invisible to the statistics
    assert residual_statistics(out, warped, target, ref_view=4)["added_abs"] == 0
    with pytest.raises(ValueError, match="shape"):
        residual_statistics(out[:3], warped, target, ref_view=4)


def test_summary_is_the_median():
    rows = [
        {
            k: float(v)
            for k in ("needed_abs", "added_abs", "amplitude", "correlation", "mse_gain", "best_scale", "scaled_gain")
        }
        for v in (1, 2, 10)
    ]
    s = summarise_residuals(rows)
    assert s["mse_gain"] == 2.0 and s["n"] == 3
