"""Volumes and loaders, transfer functions, cameras: exact small cases and clear errors for bad input."""

from __future__ import annotations

import gzip
import math

import nibabel as nib
import nrrd
import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera, random_camera
from lfnet.transfer import TransferFunction, correct_opacity
from lfnet.volume import Volume, load_volume, normalise_intensity


# ---------------------------------------------------------------------- volumes
def test_volume_geometry():
    v = Volume(np.zeros((5, 9, 17), np.float32), spacing=(4.0, 2.0, 1.0))
    assert v.physical_size == (16.0, 16.0, 16.0)
    assert v.extent == (1.0, 1.0, 1.0)
    assert v.unit_distance == pytest.approx(4.0 / 16.0)  # one voxel along the (first) longest axis


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (np.zeros((4, 4)), "3-D"),
        (np.zeros((0, 4, 4)), "at least 2 voxels"),
        (np.full((3, 3, 3), np.nan), "NaN or infinite"),
        (np.full((3, 3, 3), np.inf), "NaN or infinite"),
        (np.full((3, 3, 3), 2.0), r"\[0, 1\]"),
    ],
)
def test_bad_volumes(data, match):
    with pytest.raises(ValueError, match=match):
        Volume(data)


def test_bad_spacing():
    with pytest.raises(ValueError, match="spacing"):
        Volume(np.zeros((3, 3, 3)), spacing=(1.0, 0.0, 1.0))


def test_normalise_by_percentiles():
    x = np.arange(1001, dtype=np.float64)
    out = normalise_intensity(x, (10.0, 90.0))
    assert out[100] == pytest.approx(0.0) and out[900] == pytest.approx(1.0) and out[500] == pytest.approx(0.5)
    assert out.min() == 0.0 and out.max() == 1.0
    assert np.all(normalise_intensity(np.ones(10)) == 0.0)
    with pytest.raises(ValueError, match="NaN"):
        normalise_intensity(np.array([0.0, np.nan]))


def marker_volume_ras() -> np.ndarray:
    """An (R, A, S) array with a bright voxel at the superior-anterior-left corner region."""
    a = np.zeros((6, 7, 8), np.float32)  # i: R, j: A, k: S
    a[0, 6, 7] = 100.0  # i=0 is the most *left* (RAS: +i is right), j=6 anterior, k=7 superior
    a[5, 0, 0] = 50.0
    return a


def check_world_orientation(vol: Volume) -> None:
    """Superior → high y (H index), anterior → high z (D index), left → high x (W index)."""
    d = vol.numpy()
    z, y, x = np.unravel_index(np.argmax(d), d.shape)
    assert (z, y, x) == (d.shape[0] - 1, d.shape[1] - 1, d.shape[2] - 1)


def test_nifti_is_reoriented_and_spacing_kept(tmp_path):
    data = marker_volume_ras()
    affine = np.diag([2.0, 3.0, 4.0, 1.0])  # RAS+ axes with spacings 2, 3, 4
    nib.save(nib.Nifti1Image(data, affine), tmp_path / "v.nii.gz")
    vol = load_volume(tmp_path / "v.nii.gz", percentiles=None)
    check_world_orientation(vol)
    assert vol.spacing == (3.0, 4.0, 2.0)  # (z=A, y=S, x=L)
    # an LAS file (x flipped) describes the same anatomy: the same world volume
    flipped = nib.Nifti1Image(data[::-1].copy(), np.diag([-2.0, 3.0, 4.0, 1.0]))
    nib.save(flipped, tmp_path / "w.nii")
    np.testing.assert_array_equal(load_volume(tmp_path / "w.nii", percentiles=None).numpy(), vol.numpy())


def test_nrrd_lps_is_reoriented(tmp_path):
    data = marker_volume_ras()[::-1, ::-1].copy()  # LPS axes: flip R and A
    header = {"space": "left-posterior-superior", "space directions": np.diag([2.0, 3.0, 4.0])}
    nrrd.write(str(tmp_path / "v.nrrd"), data, header)
    vol = load_volume(tmp_path / "v.nrrd", percentiles=None)
    check_world_orientation(vol)
    assert vol.spacing == (3.0, 4.0, 2.0)


def write_mhd(path, data_ijk: np.ndarray, spacing=(1.0, 1.0, 1.0), raw_bytes: bytes | None = None):
    raw = path.with_suffix(".raw")
    raw.write_bytes(np.ascontiguousarray(data_ijk.transpose(2, 1, 0)).astype("<i2").tobytes()
                    if raw_bytes is None else raw_bytes)  # fmt: skip
    dims = " ".join(str(n) for n in data_ijk.shape)
    path.write_text(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        f"TransformMatrix = 1 0 0 0 1 0 0 0 1\nElementSpacing = {' '.join(map(str, spacing))}\n"
        f"DimSize = {dims}\nElementType = MET_SHORT\nElementDataFile = {raw.name}\n"
    )


def test_metaimage_reads_lps(tmp_path):
    data = (marker_volume_ras()[::-1, ::-1]).astype(np.int16)
    write_mhd(tmp_path / "v.mhd", data, spacing=(2.0, 3.0, 4.0))
    vol = load_volume(tmp_path / "v.mhd", percentiles=None)
    check_world_orientation(vol)
    assert vol.spacing == (3.0, 4.0, 2.0)


def test_npy_round_trip(tmp_path):
    a = np.random.default_rng(0).uniform(size=(4, 5, 6)).astype(np.float32)
    np.save(tmp_path / "a.npy", a)
    vol = load_volume(tmp_path / "a.npy", normalise=False)
    np.testing.assert_array_equal(vol.numpy(), a)
    assert vol.name == "a"


def test_unreadable_and_truncated_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_volume(tmp_path / "missing.nii")
    (tmp_path / "x.vtk").write_text("nope")
    with pytest.raises(ValueError, match="unsupported volume format"):
        load_volume(tmp_path / "x.vtk")
    np.save(tmp_path / "t.npy", np.zeros((8, 8, 8), np.float32))
    (tmp_path / "t.npy").write_bytes((tmp_path / "t.npy").read_bytes()[:300])
    with pytest.raises(ValueError, match=r"t\.npy"):
        load_volume(tmp_path / "t.npy")
    (tmp_path / "g.nii.gz").write_bytes(gzip.compress(b"garbage" * 10))
    with pytest.raises(ValueError, match=r"cannot read volume .*g\.nii\.gz"):
        load_volume(tmp_path / "g.nii.gz")
    write_mhd(tmp_path / "m.mhd", np.zeros((4, 4, 4), np.int16), raw_bytes=b"\0" * 20)
    with pytest.raises(ValueError, match="truncated data"):
        load_volume(tmp_path / "m.mhd")
    np.save(tmp_path / "flat.npy", np.zeros((8, 8), np.float32))
    with pytest.raises(ValueError, match="3-D"):
        load_volume(tmp_path / "flat.npy")


def test_nan_and_inf_voxels_are_replaced_counted_and_never_propagated(tmp_path):
    np.save(tmp_path / "nan.npy", np.full((3, 3, 3), np.nan, np.float32))
    v = load_volume(tmp_path / "nan.npy")  # all NaN: zeros, counted (lfnet-synth warns)
    assert v.meta["nonfinite_voxels"] == 27 and float(v.data.abs().max()) == 0.0
    data = np.linspace(0, 1, 4 * 5 * 6, dtype=np.float32).reshape(4, 5, 6)
    data[1, 2, 3], data[0, 0, 1], data[3, 4, 5] = np.nan, np.inf, -np.inf
    np.save(tmp_path / "some.npy", data)
    v = load_volume(tmp_path / "some.npy", percentiles=None)
    assert v.meta["nonfinite_voxels"] == 3 and bool(torch.isfinite(v.data).all())
    assert [float(v.data[i]) for i in ((1, 2, 3), (0, 0, 1), (3, 4, 5))] == [0.0, 0.0, 0.0]  # the background
    clean = data.copy()
    clean[1, 2, 3] = clean[0, 0, 1] = clean[3, 4, 5] = 0.0
    expected = (clean - clean.min()) / (clean.max() - clean.min())
    np.testing.assert_allclose(v.numpy(), expected, atol=1e-6)  # the finite voxels map as without the bad ones


# ---------------------------------------------------------------------- transfer functions
def test_tf_is_piecewise_linear_and_lut_exact_on_nodes():
    tf = TransferFunction.from_points([0.0, 0.25, 1.0], [(0, 0, 0, 0), (1, 0.5, 0, 0.4), (0, 0, 1, 1)])
    np.testing.assert_allclose(tf(np.array([0.125]))[0], [0.5, 0.25, 0, 0.2])
    lut = tf.lut(5)  # nodes 0, .25, .5, .75, 1
    np.testing.assert_allclose(lut[1], [1, 0.5, 0, 0.4], atol=1e-7)
    np.testing.assert_allclose(lut[2], [2 / 3, 1 / 3, 1 / 3, 0.6], atol=1e-6)


def test_step_tf_with_repeated_position():
    tf = TransferFunction.from_points([0.0, 0.5, 0.5, 1.0], [(0, 0, 0, 0), (0, 0, 0, 0), (1, 1, 1, 1), (1, 1, 1, 1)])
    assert tf(np.array([0.49]))[0, 3] == 0.0 and tf(np.array([0.51]))[0, 3] == 1.0


@pytest.mark.parametrize(
    ("pos", "rgba", "match"),
    [
        ([0.0, 0.6, 0.5], [(0, 0, 0, 0)] * 3, "non-decreasing"),
        ([0.0, 1.2], [(0, 0, 0, 0)] * 2, r"positions must lie in \[0, 1\]"),
        ([0.0, 1.0], [(0, 0, 0, 0), (0, 0, 2, 0)], r"RGBA values must lie in \[0, 1\]"),
        ([0.0, np.nan], [(0, 0, 0, 0)] * 2, "NaN"),
        ([0.0, 1.0], [(0, 0, 0, np.nan), (0, 0, 0, 0)], "NaN"),
        ([0.0, 1.0], [(0, 0, 0)] * 2, "shape"),
        ([], [], "at least one"),
    ],
)
def test_bad_tf_input(pos, rgba, match):
    with pytest.raises(ValueError, match=match):
        TransferFunction.from_points(pos, rgba)


def test_presets_and_random_tfs():
    assert {"head_skin", "head_bone", "head_brain", "heart_vessels", "heart_chambers"} <= set(
        TransferFunction.presets()
    )
    for name in TransferFunction.presets():
        assert TransferFunction.preset(name).max_opacity() > 0
    with pytest.raises(ValueError, match="unknown transfer-function preset"):
        TransferFunction.preset("bones")
    a, b, c = TransferFunction.random(3), TransferFunction.random(3), TransferFunction.random(4)
    np.testing.assert_array_equal(a.rgba, b.rgba)
    assert not (a.rgba.shape == c.rgba.shape and np.allclose(a.rgba, c.rgba))
    for s in range(20):
        tf = TransferFunction.random(s)
        assert tf(np.array([0.0, 0.05]))[:, 3].max() == 0.0  # air stays clear
        assert 0.1 < tf.max_opacity() <= 0.9
    assert TransferFunction.from_dict(a.to_dict()).rgba.tolist() == a.rgba.tolist()


def test_opacity_correction():
    assert float(correct_opacity(np.array(0.3), 1.0, 1.0)) == pytest.approx(0.3)
    assert float(correct_opacity(np.array(0.3), 2.0, 1.0)) == pytest.approx(1 - 0.7**2)
    assert float(correct_opacity(np.array(1.0), 0.01, 1.0)) == 1.0
    tiny = float(correct_opacity(np.array(1e-9), 1e-3, 1.0))
    assert tiny == pytest.approx(1e-12, rel=1e-6)  # no cancellation for tiny opacities
    t = correct_opacity(torch.tensor([0.0, 0.5, 1.0]), 0.5, 1.0)
    torch.testing.assert_close(t, torch.tensor([0.0, 1 - math.sqrt(0.5), 1.0]))
    with pytest.raises(ValueError, match="positive"):
        correct_opacity(np.array(0.5), 0.0, 1.0)


# ---------------------------------------------------------------------- cameras
def test_view_positions_follow_the_design_formula():
    cam = LightFieldCamera(rows=3, cols=4, baseline=0.5, eye=(0, 0, 2), target=(0, 0, 0), up=(0, 1, 0))
    assert cam.reference_index == (1, 2) and cam.reference_view == 6
    # view (row 0, col 0): two steps left, one step up
    np.testing.assert_allclose(cam.view_position(0), [-1.0, 0.5, 2.0])
    np.testing.assert_allclose(cam.view_position(11), [0.5, -0.5, 2.0])


def test_centre_ray_is_the_optical_axis_and_shear_converges():
    cam = LightFieldCamera(rows=3, cols=3, baseline=0.1, width=5, height=5, eye=(0, 0, 2), convergence=1.5)
    rays = cam.rays("all", dtype=torch.float64)
    centre = 2 * 5 + 2
    for v in range(9):
        o = rays.origins[v * 25 + centre].numpy()
        d = rays.directions[v * 25 + centre].numpy()
        # every view's centre ray passes through the reference axis point at depth Z0
        t = 1.5 / rays.z_per_t[v * 25 + centre].item()
        np.testing.assert_allclose(o + t * d, [0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(rays.directions[4 * 25 + centre].numpy(), [0, 0, -1], atol=1e-12)


def test_bad_cameras():
    with pytest.raises(ValueError, match="rows"):
        LightFieldCamera(rows=0)
    with pytest.raises(ValueError, match="baseline"):
        LightFieldCamera(baseline=-0.1)
    with pytest.raises(ValueError, match="near < far"):
        LightFieldCamera(near=2.0, far=1.0)
    with pytest.raises(ValueError, match="parallel"):
        LightFieldCamera(eye=(0, 0, 2), up=(0, 0, 1))
    with pytest.raises(ValueError, match="fov_deg"):
        LightFieldCamera(fov_deg=180.0)


def test_random_cameras_lie_between_the_radii_and_see_the_volume():
    rng = np.random.default_rng(0)
    for _ in range(50):
        cam = random_camera(rng, r_min=1.8, r_max=2.6, clip_probability=0.5)
        assert 1.8 - 1e-9 <= np.linalg.norm(cam.eye) <= 2.6 + 1e-9
        dist = np.linalg.norm(np.asarray(cam.target) - cam.eye)
        assert cam.near < dist - 0.86 and cam.far > dist + 0.86  # the whole unit box is inside the frustum depth
        assert abs(np.dot(cam.true_up, cam.forward)) < 1e-9
        if cam.clip_depth is not None:
            assert cam.near < cam.clip_depth < dist
    a = random_camera(np.random.default_rng(7))
    b = random_camera(np.random.default_rng(7))
    assert a == b
