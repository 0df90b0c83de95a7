"""Metrics against scikit-image and known cases; LPIPS plumbing without downloaded weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from lfnet.metrics import LpipsMetric, lightfield_scores, psnr, ssim, summarise


def pair(seed=0, shape=(3, 32, 40)):
    g = torch.Generator().manual_seed(seed)
    a = torch.rand(shape, generator=g, dtype=torch.float64)
    b = (a + 0.1 * torch.randn(shape, generator=g, dtype=torch.float64)).clamp(0, 1)
    return a, b


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ssim_matches_scikit_image(seed):
    a, b = pair(seed)
    ref = structural_similarity(a.numpy(), b.numpy(), data_range=1.0, channel_axis=0, gaussian_weights=True,
                                sigma=1.5, use_sample_covariance=False)  # fmt: skip
    assert float(ssim(a, b)) == pytest.approx(ref, abs=1e-4)
    assert float(ssim(a, b)) == pytest.approx(ref, abs=1e-10)  # in fact to double precision


def test_psnr_matches_scikit_image_and_a_known_offset():
    a, b = pair(3)
    assert float(psnr(a, b)) == pytest.approx(peak_signal_noise_ratio(a.numpy(), b.numpy(), data_range=1.0))
    x = torch.full((3, 16, 16), 0.25)
    assert float(psnr(x, x + 0.05)) == pytest.approx(10 * math.log10(1 / 0.05**2), abs=1e-4)  # MSE = 0.0025


def test_identical_images():
    a, _ = pair(4)
    assert math.isinf(float(psnr(a, a)))
    assert float(ssim(a, a)) == pytest.approx(1.0, abs=1e-12)


def test_batched_shapes_and_bad_input():
    a, b = pair(5, shape=(4, 3, 16, 16))
    assert psnr(a, b).shape == (4,) and ssim(a, b).shape == (4,)
    with pytest.raises(ValueError, match="same shape"):
        psnr(a, b[:2])
    with pytest.raises(ValueError, match="at least 11"):
        ssim(torch.rand(3, 8, 8), torch.rand(3, 8, 8))


def test_lightfield_scores_exclude_the_reference_view():
    a, b = pair(6, shape=(9, 3, 16, 16))
    b[4] = a[4]  # the reference view is exact
    s = lightfield_scores(b, a, reference_view=4)
    assert len(s["psnr"]["per_view"]) == 9 and math.isinf(s["psnr"]["per_view"][4])
    others = [v for i, v in enumerate(s["ssim"]["per_view"]) if i != 4]
    assert s["ssim"]["n"] == 8
    assert s["ssim"]["mean"] == pytest.approx(np.mean(others)) and s["ssim"]["std"] == pytest.approx(np.std(others))
    assert math.isfinite(s["psnr"]["mean"])


def test_summarise_ignores_non_finite_and_excluded():
    s = summarise([1.0, 2.0, float("inf"), 3.0], exclude=[0])
    assert (s.mean, s.n) == (2.5, 2)


def test_lpips_unavailable_without_weights(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    torch.hub.set_dir(str(tmp_path / "hub"))
    try:
        m = LpipsMetric.create()
    finally:
        torch.hub.set_dir(str(tmp_path / "unused"))
    assert not m.available and "weights not found" in m.reason
    with pytest.raises(RuntimeError, match="unavailable"):
        m(torch.rand(1, 3, 16, 16), torch.rand(1, 3, 16, 16))


def test_lpips_plumbing_with_a_random_backbone():
    m = LpipsMetric.create(random_backbone=True)
    assert m.available
    a = torch.rand(2, 3, 32, 32)
    same = m(a, a)
    diff = m(a, (a + 0.3).clamp(0, 1))
    assert same.shape == (2,) and torch.all(same.abs() < 1e-6)
    assert torch.all(diff > same)
