"""DICOM input: series written here with pydicom (8 slices of 16×16), checked for orientation, spacing,
HU values, padding and one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

pydicom = pytest.importorskip("pydicom")
from pydicom.dataset import Dataset, FileMetaDataset  # noqa: E402
from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, JPEGLSLossless, generate_uid  # noqa: E402

from lfnet.io.dicom import list_series, read_dicom  # noqa: E402
from lfnet.volume import load_volume  # noqa: E402

N_SLICES, SIZE = 8, 16


def lps_marker_volume() -> np.ndarray:
    """HU in an LPS-indexed array ``[i=L, j=P, k=S]``: soft tissue 40 HU, a 1000 HU marker at the
    superior-anterior-left corner and a 500 HU one at the inferior-posterior-right corner, air elsewhere."""
    a = np.full((SIZE, SIZE, N_SLICES), -1000.0)
    a[2:14, 2:14, 1:7] = 40.0
    a[SIZE - 1, 0, N_SLICES - 1] = 1000.0  # i max = left, j 0 = anterior, k max = superior
    a[0, SIZE - 1, 0] = 500.0
    return a


def make_slice(hu_ji: np.ndarray, ipp, iop, series_uid: str, *, spacing=(0.5, 0.75), slope=1.0, intercept=-1024.0,
               padding=None, description="test series", modality="CT", instance=1) -> Dataset:  # fmt: skip
    """One CT slice whose stored values are ``(hu − intercept) / slope`` (int16)."""
    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.MediaStorageSOPClassUID = CTImageStorage
    ds.file_meta.MediaStorageSOPInstanceUID = generate_uid()
    ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds.SOPClassUID = CTImageStorage
    ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID
    ds.Modality = modality
    ds.SeriesInstanceUID = series_uid
    ds.StudyInstanceUID = "1.2.826.0.1.3680043.8.498.1"
    ds.SeriesDescription = description
    ds.InstanceNumber = instance
    ds.ImagePositionPatient = [float(v) for v in ipp]
    ds.ImageOrientationPatient = [float(v) for v in iop]
    ds.PixelSpacing = [float(spacing[0]), float(spacing[1])]
    ds.Rows, ds.Columns = hu_ji.shape
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
    ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
    stored = np.round((hu_ji - intercept) / slope).astype(np.int16)
    if padding is not None:
        stored = np.where(padding, np.int16(-2000), stored)
        ds.PixelPaddingValue = -2000
    ds.PixelData = stored.tobytes()
    return ds


def write_series(folder, vol_lps=None, *, order=None, flip=False, z_positions=None, uid=None, **kw):
    """Axial series of ``vol_lps`` (``[i, j, k]``); ``flip`` stores it with reversed row/column directions."""
    vol = lps_marker_volume() if vol_lps is None else vol_lps
    folder.mkdir(parents=True, exist_ok=True)
    uid = uid or generate_uid()
    spacing = kw.pop("spacing", (0.5, 0.75))  # (between rows = along j, between columns = along i)
    zs = np.arange(N_SLICES) * 2.0 if z_positions is None else np.asarray(z_positions)
    files = []
    for k in range(vol.shape[2]) if order is None else order:
        img = vol[:, :, k].T  # [j, i]: rows go along j (posterior), columns along i (left)
        if flip:  # row direction -x (right), column direction -y (anterior): same anatomy
            img = img[::-1, ::-1]
            iop = [-1, 0, 0, 0, -1, 0]
            ipp = [(SIZE - 1) * spacing[1], (SIZE - 1) * spacing[0], zs[k]]
        else:
            iop = [1, 0, 0, 0, 1, 0]
            ipp = [0.0, 0.0, zs[k]]
        ds = make_slice(np.ascontiguousarray(img), ipp, iop, uid, spacing=spacing, instance=k + 1, **kw)
        path = folder / f"slice{k:03d}.dcm"
        ds.save_as(path, enforce_file_format=True)
        files.append(path)
    return uid, files


def assert_world_orientation(world: np.ndarray) -> None:
    """lfnet's world: z = anterior (D), y = superior (H), x = left (W)."""
    d, h, w = world.shape
    assert np.unravel_index(np.argmax(world), world.shape) == (d - 1, h - 1, w - 1)
    assert world[0, 0, 0] == pytest.approx(500.0)  # posterior, inferior, right


def test_axial_series_orientation_spacing_and_hu(tmp_path):
    write_series(tmp_path / "s")
    dv = read_dicom(tmp_path / "s")
    assert dv.data.shape == (SIZE, N_SLICES, SIZE)  # (A, S, L)
    assert dv.spacing == pytest.approx((0.5, 2.0, 0.75))  # z: between rows (P→A), y: slices, x: columns
    assert_world_orientation(dv.data)
    assert dv.data[SIZE // 2, N_SLICES // 2, SIZE // 2] == pytest.approx(40.0)  # rescale applied: HU
    assert dv.meta["modality"] == "CT" and dv.meta["n_slices"] == N_SLICES and dv.keep is None


def test_file_order_and_stored_orientation_do_not_matter(tmp_path):
    write_series(tmp_path / "a")
    write_series(tmp_path / "b", order=[3, 0, 7, 5, 1, 6, 2, 4], flip=True)
    a, b = read_dicom(tmp_path / "a"), read_dicom(tmp_path / "b")
    np.testing.assert_array_equal(a.data, b.data)
    # the same anatomy listed top-down (slice k at decreasing z) is the same volume too
    write_series(tmp_path / "c", lps_marker_volume()[:, :, ::-1], z_positions=np.arange(N_SLICES)[::-1] * 2.0)
    np.testing.assert_array_equal(read_dicom(tmp_path / "c").data, a.data)


def test_coronal_series_is_reoriented(tmp_path):
    """Coronal slices (rows along -z, i.e. downwards; normal along +y posterior) give the same world volume."""
    vol = lps_marker_volume()
    folder = tmp_path / "cor"
    folder.mkdir()
    uid = generate_uid()
    # a coronal slice at posterior position j: rows go inferior (-z), columns go left (+x)
    for j in range(SIZE):
        img = vol[:, j, ::-1].T  # [row = S reversed (k), col = i]
        ds = make_slice(np.ascontiguousarray(img), [0.0, 0.5 * j, (N_SLICES - 1) * 2.0], [1, 0, 0, 0, 0, -1], uid,
                        spacing=(2.0, 0.75), instance=j + 1)  # fmt: skip
        ds.save_as(folder / f"c{j:02d}.dcm", enforce_file_format=True)
    write_series(tmp_path / "ax")
    np.testing.assert_array_equal(read_dicom(folder).data, read_dicom(tmp_path / "ax").data)


def test_load_volume_maps_ct_through_the_window_and_padding_is_transparent(tmp_path):
    vol = lps_marker_volume()
    pad = np.zeros((SIZE, SIZE), bool)
    pad[:3, :] = True  # the first three rows of every slice lie outside the field of view
    write_series(tmp_path / "p", vol, padding=pad)
    v = load_volume(tmp_path / "p")
    assert v.meta["modality"] == "CT" and v.meta["intensity"].kind == "ct_window"
    assert v.meta["padding_voxels"] == 3 * SIZE * N_SLICES
    d = v.numpy()
    # rows 0..2 are j = 0..2 (anterior-most) = world z = D-1 .. D-3: padding → 0 (the marker there too)
    assert np.all(d[-3:] == 0.0)
    assert d[SIZE // 2, N_SLICES // 2, SIZE // 2] == pytest.approx((40 + 1024) / 4095, abs=1e-6)
    assert d[0, 0, 0] == pytest.approx((500 + 1024) / 4095, abs=1e-6)


def test_several_series_need_a_choice(tmp_path):
    uid_a, _ = write_series(tmp_path / "two" / "a", description="bone kernel")
    uid_b, _ = write_series(tmp_path / "two" / "b", description="soft kernel")
    with pytest.raises(ValueError, match=r"holds 2 series; pick one with volume\.series=UID") as err:
        load_volume(tmp_path / "two")
    msg = str(err.value)
    assert "\n" not in msg and uid_a in msg and uid_b in msg and "'bone kernel'" in msg and "8 slices" in msg
    v = load_volume(tmp_path / "two", series=uid_b)
    assert v.meta["series_uid"] == uid_b and v.meta["series_description"] == "soft kernel"
    with pytest.raises(ValueError, match=r"no series with UID 1\.2\.3"):
        load_volume(tmp_path / "two", series="1.2.3")
    assert sorted(s.n_frames for s in list_series(tmp_path / "two")) == [8, 8]


def test_missing_slice_names_the_files(tmp_path):
    _, files = write_series(tmp_path / "m")
    files[4].unlink()
    with pytest.raises(ValueError, match=r"slice003\.dcm and slice005\.dcm: 1 missing slice") as err:
        load_volume(tmp_path / "m")
    assert "\n" not in str(err.value)


def test_uneven_spacing_is_resampled(tmp_path):
    zs = np.array([0.0, 1.0, 2.0, 3.0, 4.5, 6.0, 7.5, 9.0])  # 1 mm then 1.5 mm steps
    vol = np.zeros((SIZE, SIZE, N_SLICES))
    vol[:] = zs[None, None, :] * 10.0  # HU = 10 × z: linear, so linear resampling is exact
    write_series(tmp_path / "u", vol, z_positions=zs)
    with pytest.warns(UserWarning, match="uneven slice spacing"):
        dv = read_dicom(tmp_path / "u")
    assert dv.spacing[1] == pytest.approx(1.0) and dv.data.shape[1] == 10
    np.testing.assert_allclose(dv.data[0, :, 0], np.arange(10) * 10.0, atol=1e-4)
    assert dv.meta["resampled"]["gaps_mm"] == [1.0, 1.5]


def test_gantry_tilt_is_straightened(tmp_path):
    """Slices shifted by one column per slice (a tilted stack) are shifted back in their plane."""
    vol = np.full((SIZE, SIZE, N_SLICES), -1000.0)
    vol[6:8, 6:8, :] = 700.0  # a rod through all slices, straight in patient space
    folder = tmp_path / "tilt"
    folder.mkdir()
    uid = generate_uid()
    for k in range(N_SLICES):
        # the slice's origin moves 0.75 mm (one column) to the left per slice; its content moves back
        img = np.roll(vol[:, :, k], -k, axis=0).T
        ds = make_slice(np.ascontiguousarray(img), [0.75 * k, 0.0, 2.0 * k], [1, 0, 0, 0, 1, 0], uid, instance=k)
        ds.save_as(folder / f"t{k}.dcm", enforce_file_format=True)
    with pytest.warns(UserWarning, match="gantry tilt"):
        dv = read_dicom(folder)
    # world x = L = i: the rod stays at columns 6..7 in every slice (where the slice covers it)
    for k in range(N_SLICES - 1):
        cols = np.flatnonzero(dv.data[SIZE - 7, k] > 0)
        assert cols.tolist() == [6, 7], (k, cols)
        assert not dv.keep[:, k, :k].any() and dv.keep[:, k, k:].all()  # columns the slice did not cover: padding
    assert "gantry tilt" in dv.meta["resampled"]["reason"]


def test_mixed_sizes_duplicates_and_undecodable_data(tmp_path):
    _, files = write_series(tmp_path / "mix")
    ds = pydicom.dcmread(files[2])
    bigger = make_slice(np.zeros((20, SIZE)), ds.ImagePositionPatient, ds.ImageOrientationPatient,
                        ds.SeriesInstanceUID)  # fmt: skip
    bigger.save_as(files[2], enforce_file_format=True)
    with pytest.raises(ValueError, match=r"slice002\.dcm: slice size 20x16 differs"):
        load_volume(tmp_path / "mix")

    _, files = write_series(tmp_path / "dup")
    ds = pydicom.dcmread(files[1])
    ds.ImagePositionPatient = pydicom.dcmread(files[0]).ImagePositionPatient
    ds.save_as(files[1], enforce_file_format=True)
    with pytest.raises(ValueError, match="lie at the same position"):
        load_volume(tmp_path / "dup")

    _, files = write_series(tmp_path / "jls")
    ds = pydicom.dcmread(files[5])
    ds.file_meta.TransferSyntaxUID = JPEGLSLossless
    from pydicom.encaps import encapsulate

    ds.PixelData = encapsulate([b"\xff\xd8 not a JPEG-LS stream \xff\xd9"])
    ds["PixelData"].VR = "OB"
    ds.save_as(files[5], enforce_file_format=True)
    with pytest.raises(ValueError, match=r"slice005\.dcm: cannot decode pixel data in JPEG-LS Lossless") as err:
        load_volume(tmp_path / "jls")
    assert "\n" not in str(err.value)


def test_multiframe_enhanced_file(tmp_path):
    """An enhanced multi-frame file with per-frame positions gives the same volume as the slices."""
    write_series(tmp_path / "ref")
    vol = lps_marker_volume()
    ds = make_slice(vol[:, :, 0].T.copy(), [0, 0, 0], [1, 0, 0, 0, 1, 0], generate_uid())
    for key in ("ImagePositionPatient", "ImageOrientationPatient", "PixelSpacing", "RescaleSlope",
                "RescaleIntercept"):  # fmt: skip
        del ds[key]
    ds.NumberOfFrames = N_SLICES
    shared = Dataset()
    orient, measures, transform = Dataset(), Dataset(), Dataset()
    orient.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    measures.PixelSpacing = [0.5, 0.75]
    transform.RescaleSlope, transform.RescaleIntercept = 1.0, -1024.0
    shared.PlaneOrientationSequence = [orient]
    shared.PixelMeasuresSequence = [measures]
    shared.PixelValueTransformationSequence = [transform]
    ds.SharedFunctionalGroupsSequence = [shared]
    per = []
    order = [5, 2, 7, 0, 1, 4, 3, 6]  # frames stored out of order
    for k in order:
        fg, pos = Dataset(), Dataset()
        pos.ImagePositionPatient = [0.0, 0.0, 2.0 * k]
        fg.PlanePositionSequence = [pos]
        per.append(fg)
    ds.PerFrameFunctionalGroupsSequence = per
    frames = np.stack([np.round(vol[:, :, k].T + 1024).astype(np.int16) for k in order])
    ds.PixelData = frames.tobytes()
    ds.save_as(tmp_path / "multi.dcm", enforce_file_format=True)
    np.testing.assert_array_equal(read_dicom(tmp_path / "multi.dcm").data, read_dicom(tmp_path / "ref").data)
    v = load_volume(tmp_path / "multi.dcm")
    assert v.meta["modality"] == "CT" and v.name == "multi"


def test_not_dicom_and_single_slice(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("hello")
    with pytest.raises(ValueError, match="no DICOM image files found"):
        load_volume(tmp_path / "empty")
    write_series(tmp_path / "one", order=[0])
    with pytest.raises(ValueError, match=r"a single slice .* is not a volume"):
        load_volume(tmp_path / "one")
    np.save(tmp_path / "a.npy", np.zeros((3, 3, 3), np.float32))
    with pytest.raises(ValueError, match="applies to DICOM folders only"):
        load_volume(tmp_path / "a.npy", series="1.2")
