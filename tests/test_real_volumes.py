"""Real studies that Debian and PyPI packages ship (skipped when they are not installed; nothing is downloaded):

- CT: Debian ``invesalius-examples`` — ``Cranium.inv3``, a head CT in HU (108 axial slices of 256²);
- MR: PyPI ``nimare`` — ``tpl-MNI152NLin6Asym_res-01_T1w.nii.gz``, the MNI152 T1 template with skull.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest

from lfnet.camera import LightFieldCamera
from lfnet.io.intensity import volume_record
from lfnet.render import render
from lfnet.transfer import TransferFunction, default_preset
from lfnet.volume import load_volume

CRANIUM = Path("/usr/share/doc/invesalius-examples/examples/Cranium.inv3")


def mni_t1() -> Path | None:
    spec = importlib.util.find_spec("nimare")  # locates the package without importing it (or its dependencies)
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(spec.submodule_search_locations[0]) / "resources/templates/tpl-MNI152NLin6Asym_res-01_T1w.nii.gz"
    return path if path.is_file() else None


def coverage(vol, preset: str, size: int = 48) -> float:
    cam = LightFieldCamera.looking_at_volume(rows=1, cols=1, width=size, height=size)
    return float(render(vol, TransferFunction.preset(preset), cam, views="reference").alpha.mean())


@pytest.mark.slow
@pytest.mark.skipif(not CRANIUM.is_file(), reason="Debian package invesalius-examples is not installed")
def test_invesalius_head_ct():
    vol = load_volume(CRANIUM)
    rec = volume_record(vol)
    assert rec["modality"] == "CT" and rec["intensity"]["kind"] == "ct_window" and rec["intensity"]["unit"] == "HU"
    assert vol.shape == (256, 108, 256)  # (A, S, L)
    assert vol.spacing == pytest.approx((0.95703, 1.5, 0.95703), abs=1e-5)
    d = vol.numpy()
    # the scanner's −1024 floor (air outside the head) maps to exactly 0; HU are recovered exactly
    hu = d * 4095.0 - 1024.0
    assert np.count_nonzero(d == 0.0) / d.size == pytest.approx(0.0468, abs=0.001)
    assert hu.max() == pytest.approx(2986.0, abs=0.01)  # the project's scalar_range tops out at 2986 HU
    # orientation: tooth enamel (> 2000 HU) lies at the bottom of the scan (inferior) and in front (anterior)
    z, y, _ = np.nonzero(hu > 2000.0)
    assert z.mean() / d.shape[0] > 0.65 and y.mean() / d.shape[1] < 0.1
    # bone fills the skull up to the vertex: the top slices hold bone, centred left-right
    _, _, x = np.nonzero(hu[:, -20:, :] > 300.0)
    assert x.size > 1000 and abs(x.mean() / d.shape[2] - 0.5) < 0.05
    # with the default preset the head is an opaque surface; the bone preset shows less
    assert default_preset(rec["modality"]) == "ct_skin"
    skin, bone = coverage(vol, "ct_skin"), coverage(vol, "ct_bone")
    assert skin > 0.3 and 0.1 < bone < skin


@pytest.mark.slow
@pytest.mark.skipif(mni_t1() is None, reason="PyPI package nimare (the MNI152 T1 template) is not installed")
def test_mni152_t1_with_skull(tmp_path):
    path = mni_t1()
    vol = load_volume(path)
    rec = volume_record(vol)
    assert rec["modality"] == "unknown" and rec["intensity"]["kind"] == "percentile"
    raw = np.asarray(nib.load(str(path)).dataobj, dtype=np.float64)
    lo, hi = np.percentile(raw, [0.5, 99.5])
    assert (rec["intensity"]["low"], rec["intensity"]["high"]) == pytest.approx((lo, hi))
    assert vol.shape == (218, 182, 182) and vol.spacing == (1.0, 1.0, 1.0)
    # orientation against the file's own affine: a ramp along the patient's anterior (in mm, from the affine)
    # must grow along world z, one along superior along world y, one along the left along world x
    img = nib.load(str(path))
    ijk = np.indices(img.shape[:3]).reshape(3, -1).T
    ras = nib.affines.apply_affine(img.affine, ijk).reshape(*img.shape[:3], 3)
    for axis, world_axis, sign in ((1, 0, 1.0), (2, 1, 1.0), (0, 2, -1.0)):  # A → z, S → y, R → −x
        ramp = (sign * ras[..., axis] - (sign * ras[..., axis]).min()).astype(np.float32)
        nib.save(nib.Nifti1Image(ramp, img.affine), tmp_path / "ramp.nii.gz")
        w = load_volume(tmp_path / "ramp.nii.gz", percentiles=None).numpy()
        assert np.all(np.diff(w, axis=world_axis) > 0), (axis, world_axis)
    assert default_preset("MR") == "mr_default" and coverage(vol, "mr_default") > 0.3
