"""Metrics against scikit-image and known cases; LPIPS plumbing without downloaded weights; ST-LPIPS from the
checkpoint its package ships, with network access made impossible."""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import socket
import sys
import types
import urllib.request

import numpy as np
import pytest
import torch
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from lfnet.jsonio import dumps
from lfnet.metrics import (
    STLPIPS_MIN_SIZE,
    LpipsMetric,
    StLpipsMetric,
    lightfield_scores,
    psnr,
    score_text,
    ssim,
    stlpips_weights_path,
    summarise,
)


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
    # the exact reference view is lossless: PSNR null (DESIGN §6), listed as identical
    assert len(s["psnr"]["per_view"]) == 9 and s["psnr"]["per_view"][4] is None
    assert s["psnr"]["identical_views"] == [4]
    others = [v for i, v in enumerate(s["ssim"]["per_view"]) if i != 4]
    assert s["ssim"]["n"] == 8
    assert s["ssim"]["mean"] == pytest.approx(np.mean(others)) and s["ssim"]["std"] == pytest.approx(np.std(others))
    assert math.isfinite(s["psnr"]["mean"])


def test_summarise_ignores_non_finite_and_excluded():
    s = summarise([1.0, 2.0, float("inf"), 3.0], exclude=[0])
    assert (s.mean, s.n, s.identical) == (2.5, 2, 1)
    assert s.to_dict() == {"mean": 2.5, "std": 0.5, "n": 2, "identical": 1}


def test_identical_views_give_null_psnr_with_the_reason_and_valid_json():
    a = torch.rand(4, 3, 12, 12, generator=torch.Generator().manual_seed(0))
    s = lightfield_scores(a.clone(), a, reference_view=1)
    assert s["psnr"]["mean"] is None and s["psnr"]["std"] is None and s["psnr"]["reason"] == "identical"
    assert s["psnr"]["per_view"] == [None] * 4 and s["psnr"]["identical_views"] == [0, 1, 2, 3]
    assert s["psnr"]["identical"] == 3 and s["psnr"]["n"] == 0
    assert s["ssim"]["mean"] == pytest.approx(1.0)  # SSIM of identical images is defined: 1
    assert json.loads(dumps(s)) == s  # strict JSON: no NaN, no Infinity


def test_a_single_view_has_nothing_to_score():
    a = torch.rand(1, 3, 12, 12, generator=torch.Generator().manual_seed(1))
    b = (a + 0.01).clamp(0, 1)
    s = lightfield_scores(b, a, reference_view=0)
    for m in ("psnr", "ssim"):
        assert s[m]["mean"] is None and s[m]["reason"] == "no views besides the reference" and s[m]["n"] == 0
    assert s["psnr"]["per_view"][0] == pytest.approx(float(psnr(b, a)[0]))  # per-view values are kept
    assert "no views besides the reference" in score_text(s["psnr"], " dB")


def test_mean_excludes_identical_views_and_counts_them():
    a = torch.rand(3, 3, 12, 12, generator=torch.Generator().manual_seed(2))
    b = a.clone()
    b[2] = (a[2] + 0.1).clamp(0, 1)
    s = lightfield_scores(b, a, reference_view=0)
    expected = float(psnr(b[2:], a[2:])[0])
    assert s["psnr"]["mean"] == pytest.approx(expected) and s["psnr"]["n"] == 1 and s["psnr"]["identical"] == 1
    assert score_text(s["psnr"], " dB") == f"{expected:.2f} dB"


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


# ---------------------------------------------------------------- ST-LPIPS (the shipped checkpoint, no download)
def _stlpips() -> StLpipsMetric:
    m = StLpipsMetric.create()
    if not m.available:
        pytest.skip(m.reason)
    return m


def _stripes(size: int = 64) -> torch.Tensor:
    x = torch.linspace(-1, 1, size)
    return (0.5 + 0.45 * torch.sin(12 * x)).expand(1, 3, size, size).contiguous()


def test_st_lpips_builds_without_any_download(tmp_path, monkeypatch):
    """No network access: every way torch, torchvision or urllib could fetch something raises."""

    def no_network(*args, **kwargs):
        raise AssertionError("ST-LPIPS tried to fetch something")

    monkeypatch.setenv("TORCH_HOME", str(tmp_path))  # an empty cache: no torchvision weights either
    monkeypatch.setattr(socket.socket, "connect", no_network)
    monkeypatch.setattr(socket, "create_connection", no_network)
    monkeypatch.setattr(urllib.request, "urlopen", no_network)
    monkeypatch.setattr(torch.hub, "download_url_to_file", no_network)
    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", no_network)
    m = _stlpips()
    assert m.reason is None and not any(p.requires_grad for p in m.model.parameters())
    a = torch.rand(2, 3, 32, 32)
    assert m(a, a.flip(-1)).shape == (2,)
    assert not any(tmp_path.iterdir())


def test_st_lpips_of_identical_images_is_zero():
    m = _stlpips()
    a = torch.rand(3, 3, 40, 48)
    same = m(a, a.clone())
    assert same.dtype == torch.float64 and same.shape == (3,) and torch.all(same == 0)
    assert torch.all(m(a, (a + 0.2).clamp(0, 1)) > 1e-3)


def test_st_lpips_equals_the_packages_own_network(monkeypatch):
    """The network built here gives the package's ``LPIPS(net="alex", variant="shift_tolerant")`` values (its module
    imports IPython and torchsummary at the top, stubbed here; neither is used for the metric)."""
    m = _stlpips()
    monkeypatch.setitem(sys.modules, "torchsummary", types.SimpleNamespace(summary=None))
    monkeypatch.setitem(sys.modules, "IPython", types.SimpleNamespace(embed=None))
    for name in [k for k in sys.modules if k.startswith("stlpips_pytorch")]:
        monkeypatch.delitem(sys.modules, name)
    stlpips = importlib.import_module("stlpips_pytorch.stlpips")
    ref = stlpips.LPIPS(net="alex", variant="shift_tolerant", verbose=False).eval()
    torch.manual_seed(0)
    a = torch.rand(3, 3, 37, 45)
    b = (a + 0.1 * torch.randn_like(a)).clamp(0, 1)
    with torch.no_grad():
        want = ref(a * 2 - 1, b * 2 - 1).reshape(-1).double()
    torch.testing.assert_close(m(a, b), want, rtol=1e-6, atol=1e-9)
    # the blur-pool filters built here are the checkpoint's
    state = torch.load(stlpips_weights_path(), map_location="cpu", weights_only=True)
    torch.testing.assert_close(m.model.net.slice2[1].filt, state["net.slice2.4.filt"], rtol=0, atol=0)


def test_st_lpips_tolerates_a_one_pixel_shift():
    """A 1-pixel shift scores lower under ST-LPIPS than under the random-backbone LPIPS plumbing, and far lower
    than noise of the same mean squared error."""
    m = _stlpips()
    img = _stripes()
    a, b = img[..., :, 1:], img[..., :, :-1]  # the same image moved by one pixel
    torch.manual_seed(0)
    lp = LpipsMetric.create(random_backbone=True)
    if not lp.available:
        pytest.skip(lp.reason)
    shifted = float(m(a, b)[0])
    assert shifted < float(lp(a, b)[0])
    noise = (a + (a - b).pow(2).mean().sqrt() * torch.randn_like(a)).clamp(0, 1)
    assert shifted < float(m(a, noise)[0]) / 10


def test_st_lpips_errors_and_unavailable(monkeypatch):
    m = _stlpips()
    lo = STLPIPS_MIN_SIZE - 1
    with pytest.raises(ValueError, match=f"at least {STLPIPS_MIN_SIZE}×{STLPIPS_MIN_SIZE} pixels; got {lo}×{lo}"):
        m(torch.rand(1, 3, lo, lo), torch.rand(1, 3, lo, lo))
    assert m(torch.rand(1, 3, STLPIPS_MIN_SIZE, STLPIPS_MIN_SIZE), torch.rand(1, 3, 21, 21)).shape == (1,)
    with pytest.raises(ValueError, match="same shape"):
        m(torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 31))
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None)
    gone = StLpipsMetric.create()
    assert not gone.available and "stlpips-pytorch package" in gone.reason
    with pytest.raises(RuntimeError, match="ST-LPIPS unavailable"):
        gone(torch.rand(1, 3, 32, 32), torch.rand(1, 3, 32, 32))


def test_st_lpips_against_cached_reference_features():
    m = _stlpips()
    torch.manual_seed(1)
    a, b = torch.rand(4, 3, 33, 30), torch.rand(4, 3, 33, 30)
    torch.testing.assert_close(m(a, b_features=m.reference(b)), m(a, b), rtol=0, atol=0)
    with pytest.raises(ValueError, match="either b or b_features"):
        m(a)
    with pytest.raises(ValueError, match="same shape as the reference features"):
        m(torch.rand(4, 3, 40, 30), b_features=m.reference(b))
