"""Modality detection, the fixed CT window, CT presets in HU and the record for timings.json."""

from __future__ import annotations

import json

import nibabel as nib
import nrrd
import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.io.intensity import CT_WINDOW, IntensityMapping, choose_mapping, looks_like_ct, volume_record
from lfnet.render import render
from lfnet.transfer import CT_PRESETS_HU, TransferFunction, default_preset
from lfnet.volume import Volume, load_volume, normalise_intensity


def ct_like(shape=(24, 24, 24), seed=0, body=True, padding=True) -> np.ndarray:
    """HU: padding −3024 outside a cylinder, air ≈ −1000 inside it, a soft-tissue ball (40) with a bone core."""
    rng = np.random.default_rng(seed)
    zz, yy, xx = np.meshgrid(*[np.linspace(-1, 1, n) for n in shape], indexing="ij")
    hu = -1000.0 + rng.normal(0, 15, shape)
    if body:
        r = np.sqrt(xx**2 + yy**2 + zz**2)
        hu[r < 0.6] = 40.0
        hu[r < 0.25] = 1200.0
    if padding:
        hu[np.sqrt(xx**2 + zz**2) > 0.95] = -3024.0
    return hu


def test_mapping_is_exact_and_invertible():
    m = IntensityMapping.ct()
    assert (m.low, m.high) == CT_WINDOW and m.unit == "HU"
    hu = np.array([-3024.0, -1024.0, -1000.0, 0.0, 3071.0, 5000.0])
    t = m(hu)
    np.testing.assert_allclose(t, [0, 0, 24 / 4095, 1024 / 4095, 1, 1], rtol=0, atol=1e-7)
    np.testing.assert_allclose(m.inverse(t[2:5]), hu[2:5], atol=1e-3)
    assert m(hu, padding=hu == 3071.0)[4] == 0.0  # padding → transparent whatever its value
    assert json.loads(json.dumps(m.to_dict())) == {"kind": "ct_window", "low": -1024.0, "high": 3071.0,
                                                   "unit": "HU", "window": [-1024.0, 3071.0]}  # fmt: skip
    with pytest.raises(ValueError, match="low <= high"):
        IntensityMapping("percentile", 2.0, 1.0)


@pytest.mark.parametrize(
    ("data", "expected", "why"),
    [
        (ct_like(), True, "HU-like"),
        (ct_like(padding=False), True, "HU-like"),
        (ct_like(body=False), True, "HU-like"),  # air and padding only is still a CT
        (np.random.default_rng(0).uniform(0, 900, (20, 20, 20)), False, "not Hounsfield"),
        (np.random.default_rng(0).uniform(-1000, 3000, (20, 20, 20)), False, "no air mode"),
        (np.full((8, 8, 8), -3024.0), False, "padding only"),
    ],
)
def test_ct_detection_rule(data, expected, why):
    is_ct, reason = looks_like_ct(data)
    assert is_ct is expected and why in reason


def test_nrrd_in_hu_is_detected_and_windowed(tmp_path):
    hu = ct_like().astype(np.int16)
    nrrd.write(str(tmp_path / "ct.nrrd"), hu, {"space": "left-posterior-superior", "space directions": np.eye(3)})
    v = load_volume(tmp_path / "ct.nrrd")  # the default percentiles do not matter for a CT
    assert v.meta["modality"] == "CT" and v.meta["intensity"].kind == "ct_window"
    raw = np.sort(np.unique(hu))
    d = v.numpy()
    # every voxel is exactly (HU + 1024) / 4095, clipped: padding and air at 0 … bone at (1200 + 1024) / 4095
    assert d.min() == 0.0 and d.max() == pytest.approx((1200 + 1024) / 4095, abs=1e-7)
    assert np.count_nonzero(d == 0.0) == np.count_nonzero(hu <= -1024)
    assert raw[0] == -3024
    # the old behaviour stays one option away
    old = load_volume(tmp_path / "ct.nrrd", intensity="percentile")
    assert old.meta["intensity"].kind == "percentile" and old.numpy().max() == 1.0


def test_mr_keeps_the_robust_percentiles(tmp_path):
    rng = np.random.default_rng(1)
    mr = rng.gamma(2.0, 200.0, (12, 14, 16)).astype(np.float32)
    nib.save(nib.Nifti1Image(mr, np.eye(4)), tmp_path / "t1.nii.gz")
    v = load_volume(tmp_path / "t1.nii.gz")
    assert v.meta["modality"] == "unknown" and v.meta["intensity"].kind == "percentile"
    lo, hi = np.percentile(mr, [0.5, 99.5])
    assert (v.meta["intensity"].low, v.meta["intensity"].high) == pytest.approx((lo, hi))
    expected = np.transpose(normalise_intensity(mr), (1, 2, 0))[:, :, ::-1]  # RAS → (A, S, L)
    np.testing.assert_array_equal(v.numpy(), expected)
    rec = volume_record(v)
    assert rec["modality"] == "unknown" and rec["intensity"]["percentiles"] == [0.5, 99.5]
    assert "not Hounsfield" in rec["intensity"]["reason"]
    json.dumps(rec)


def test_choose_mapping_options():
    hu = ct_like()
    assert choose_mapping(hu, "CT").kind == "ct_window"
    assert choose_mapping(hu, "unknown", intensity="ct").kind == "ct_window"
    m = choose_mapping(hu, "CT", percentiles=None, intensity="percentile")
    assert m.kind == "minmax" and (m.low, m.high) == (hu.min(), hu.max())
    keep = hu > -2000
    m = choose_mapping(hu, "MR", percentiles=(0.0, 100.0), keep=keep)
    assert m.low == pytest.approx(hu[keep].min())  # padding left out of the percentiles
    with pytest.raises(ValueError, match="intensity must be"):
        choose_mapping(hu, "CT", intensity="hu")


def test_ct_presets_are_keyed_in_hu():
    m = IntensityMapping.ct()
    for name, points in CT_PRESETS_HU.items():
        tf = TransferFunction.preset(name)
        hu = np.array([p[0] for p in points])
        rgba = np.array([p[1] for p in points])
        np.testing.assert_allclose(tf(m(hu)), rgba, atol=1e-5, err_msg=name)  # m() returns float32
        assert tf(m(np.array([-3024.0, -1024.0, -1000.0, -600.0])))[:, 3].max() == 0.0, name  # air, padding clear
    bone = TransferFunction.preset("ct_bone")
    assert bone(m(np.array([40.0])))[0, 3] == 0.0 and bone(m(np.array([1000.0])))[0, 3] > 0.7
    skin = TransferFunction.preset("ct_skin")
    assert skin(m(np.array([0.0])))[0, 3] == pytest.approx(0.8)
    assert {"ct_skin", "ct_bone", "ct_soft_tissue", "ct_vessels"} <= set(TransferFunction.presets())


def test_default_preset_per_modality():
    assert default_preset("CT") == "ct_skin" and default_preset("ct") == "ct_skin"
    assert default_preset("MR") == "mr_default" and default_preset("unknown") == "mr_default"
    assert default_preset(None) is None
    for modality in ("CT", "MR"):
        assert default_preset(modality) in TransferFunction.presets()


def test_air_and_padding_only_ct_renders_empty_with_defaults(tmp_path):
    """A CT of nothing (air −1000 ± noise inside the field of view, −3024 outside) is an empty picture."""
    hu = ct_like(shape=(16, 18, 20), body=False).astype(np.int16)
    nrrd.write(str(tmp_path / "air.nrrd"), hu, {"space": "left-posterior-superior", "space directions": np.eye(3)})
    v = load_volume(tmp_path / "air.nrrd")
    assert v.meta["modality"] == "CT"
    cam = LightFieldCamera.looking_at_volume(rows=1, cols=3, baseline=0.02, width=12, height=10)
    for name in (default_preset(v.meta["modality"]), *CT_PRESETS_HU):
        res = render(v, TransferFunction.preset(name), cam, views="all")
        assert torch.count_nonzero(res.alpha) == 0, name
        assert torch.count_nonzero(res.rgb) == 0, name  # the background (black), exactly
    # the same volume with a body is not empty: the test would see a failure of the mapping
    body = Volume(IntensityMapping.ct()(ct_like(shape=(16, 18, 20))), name="body")
    assert render(body, TransferFunction.preset("ct_skin"), cam, views="reference").alpha.max() > 0.5


def test_volume_record_of_a_phantom_and_a_dicom_like_meta():
    v = Volume(np.zeros((4, 4, 4), np.float32))
    assert volume_record(v) == {
        "modality": "none",
        "intensity": {"kind": "as built", "reason": "a volume built in code (a phantom)"},
    }
    v.meta.update(modality="CT", intensity=IntensityMapping.ct(), modality_reason="CT from the file's modality field",
                  padding_voxels=12)  # fmt: skip
    rec = volume_record(v)
    assert rec["modality"] == "CT" and rec["intensity"]["kind"] == "ct_window" and rec["padding_voxels"] == 12
    json.dumps(rec)
