"""Looking Glass presets, the horizontal sweep camera, quilt files with their metadata, and tf.png."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from PIL import Image

from lfnet.display.looking_glass import DEVICES, LookingGlassDevice, device, lkg_camera, quilt_metadata, write_quilt
from lfnet.display.tf_preview import tf_preview
from lfnet.io.intensity import IntensityMapping
from lfnet.lightfield import quilt
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

# the vendor's published table (cols, rows, quilt width, quilt height, aspect)
TABLE = {
    "lkg_go": (11, 6, 4092, 4092, 0.5625),
    "lkg_portrait": (8, 6, 3360, 3360, 0.75),
    "lkg_16_landscape": (7, 7, 5999, 5999, 16 / 9),
    "lkg_16_portrait": (11, 6, 5995, 6000, 0.5625),
    "lkg_32_landscape": (7, 7, 8190, 8190, 16 / 9),
    "lkg_32_portrait": (11, 6, 8184, 8184, 0.5625),
    "lkg_65": (8, 9, 8192, 8192, 16 / 9),
    "lkg_legacy": (5, 9, 4096, 4096, 1.6),
}


def test_device_table():
    assert set(DEVICES) == set(TABLE)
    for name, (c, r, w, h, a) in TABLE.items():
        d = device(name)
        assert (d.cols, d.rows, d.quilt_width, d.quilt_height) == (c, r, w, h)
        assert d.aspect == pytest.approx(a) and d.view_cone_deg == 40.0
        tw, th = d.tile_size
        assert tw * c <= w < (tw + 1) * c and th * r <= h < (th + 1) * r
        vw, vh = d.view_size()
        assert abs(vw / vh - a) < 0.01 and abs(vw * vh - tw * th) / (tw * th) < 0.01
    assert device("lkg_portrait").quilt_filename == "quilt_qs8x6a0.75.png"
    assert device("lkg_legacy").tile_size == (819, 455)  # HoloPlay's 45-view "hi-res" quilt
    with pytest.raises(ValueError, match="unknown display 'lkg_99'; known: lkg_go"):
        device("lkg_99")


@pytest.mark.parametrize("name", ["lkg_portrait", "lkg_16_landscape"])
def test_sweep_is_horizontal_converged_and_spans_the_cone(name):
    dev = device(name)
    cam = lkg_camera(name, scale=0.05)
    n = dev.n_views
    assert cam.grid == (1, n) and cam.reference_index == (0, n // 2)
    d = cam.convergence
    assert d == pytest.approx(0.6 / math.tan(math.radians(7.0)))
    pos = np.stack([cam.view_position(k) for k in range(n)])
    np.testing.assert_allclose(pos[:, 1:], [[0.0, d]] * n, atol=1e-12)  # a horizontal line at distance D
    np.testing.assert_allclose(np.diff(pos[:, 0]), cam.baseline, rtol=1e-12)  # view 0 leftmost
    np.testing.assert_allclose(pos[n // 2], [0, 0, d], atol=1e-12)  # the reference on the axis
    span = pos[-1, 0] - pos[0, 0]
    assert span == pytest.approx(2 * d * math.tan(math.radians(20.0)))
    if n % 2:  # odd: symmetric, the end views at ±20°
        assert math.degrees(math.atan2(pos[-1, 0], d)) == pytest.approx(20.0)
    # every view's centre ray passes through the volume centre (sheared views converge there)
    rays = cam.rays("all", dtype=torch.float64)
    h, w = cam.height, cam.width
    for k in (0, n // 2, n - 1):
        # the image centre lies between pixels for even sizes: average the central rays' directions, scaled to
        # a unit forward component (linear in the image-plane position, so the mean is the centre's direction)
        ys = [h // 2 - 1, h // 2] if h % 2 == 0 else [h // 2]
        xs = [w // 2 - 1, w // 2] if w % 2 == 0 else [w // 2]
        idx = [k * h * w + y * w + x for y in ys for x in xs]
        o = rays.origins[idx[0]].numpy()
        dvec = (rays.directions[idx] / rays.z_per_t[idx, None]).numpy().mean(axis=0)
        t = -o[2] / dvec[2]
        np.testing.assert_allclose(o + t * dvec, [0, 0, 0], atol=1e-9)
    with pytest.raises(ValueError, match="view_cone_deg"):
        lkg_camera(name, view_cone_deg=200)


def coloured_views(n: int, h: int, w: int) -> torch.Tensor:
    """View k is a constant colour that encodes k."""
    k = torch.arange(n, dtype=torch.float32)
    col = torch.stack([k / 255.0, 1.0 - k / 255.0, torch.full_like(k, 0.5)], dim=1)
    return col[:, :, None, None].expand(n, 3, h, w).contiguous()


def test_quilt_pads_to_the_device_size():
    lf = coloured_views(6, 4, 5)
    q = quilt(lf, (1, 6), 3, 2, size=(16, 9))
    assert q.shape == (3, 9, 16)
    assert torch.all(q[:, 0, :] == 0) and torch.all(q[:, :, 15] == 0)  # spare row on top, column on the right
    torch.testing.assert_close(q[:, 5, 0], lf[0, :, 0, 0])  # view 0: bottom-left
    torch.testing.assert_close(q[:, 1, 10], lf[5, :, 0, 0])  # view 5: top-right tile
    with pytest.raises(ValueError, match="smaller than"):
        quilt(lf, (1, 6), 3, 2, size=(14, 8))


def test_write_quilt_layout_and_vendor_metadata(tmp_path):
    dev = LookingGlassDevice("lkg_test", "test", 3, 2, 31, 21, 1.0)  # tiles 10 × 10, one spare column and row
    lf = coloured_views(6, 7, 7)  # resampled to the tile size
    path = write_quilt(lf, dev, tmp_path)
    assert path.name == "quilt_qs3x2a1.png"
    img = Image.open(path)
    arr = np.asarray(img.convert("RGB"))
    assert arr.shape == (21, 31, 3)
    expect = np.round(lf[:, :, 0, 0].numpy() * 255).astype(np.uint8)
    for k in range(6):
        row_up, col = divmod(k, 3)
        y0 = 21 - (row_up + 1) * 10
        tile = arr[y0 : y0 + 10, col * 10 : col * 10 + 10]
        assert (tile == expect[k]).all(), k
    assert (arr[0] == 0).all() and (arr[:, 30] == 0).all()
    comment = img.getexif().get_ifd(0x8769)[0x9286]
    comment = comment if isinstance(comment, str) else comment.decode("ascii")
    meta = json.loads(comment[comment.index("{") :])
    assert meta == {"LKGNumViews": 6, "LKGRows": 2, "LKGColumns": 3, "LKGAspect": 1.0, "LKGType": "Image"}
    sidecar = json.loads((tmp_path / "quilt_qs3x2a1.png.json").read_text())
    assert sidecar["mediaType"] == "quilt"
    assert sidecar["quilt_settings"] == {"viewX": 3, "viewY": 2, "viewTotal": 6, "aspect": 1.0, "invertViews": False}
    with pytest.raises(ValueError, match="V=5 views but grid 1x6"):
        write_quilt(lf[:5], dev, tmp_path)


def test_portrait_quilt_is_written_at_3360(tmp_path):
    """Acceptance: display=lkg_portrait writes quilt_qs8x6a0.75.png at 3360 × 3360."""
    dev = device("lkg_portrait")
    path = write_quilt(coloured_views(48, 8, 6), dev, tmp_path)
    assert path.name == "quilt_qs8x6a0.75.png"
    img = Image.open(path)
    assert img.size == (3360, 3360)
    arr = np.asarray(img.convert("RGB"))
    assert tuple(arr[-1, 0]) == (0, 255, 128) and tuple(arr[0, -1]) == (47, 208, 128)  # view 0, view 47
    assert quilt_metadata(dev)["sidecar"]["quilt_settings"]["aspect"] == 0.75


def test_tf_preview_draws_colour_opacity_and_histogram(tmp_path):
    tf = TransferFunction.from_points([0.0, 0.5, 1.0], [(1, 0, 0, 0), (0, 1, 0, 0.5), (0, 0, 1, 1)], name="t")
    data = np.zeros((8, 8, 8), np.float32)
    data[:, :, 4:] = 0.75  # two intensities: 0 and 0.75
    vol = Volume(data)
    vol.meta["intensity"] = IntensityMapping.ct()
    w, h, strip, axis = 101, 96, 16, 20
    path = tf_preview(tf, vol, tmp_path / "tf.png", width=w, height=h, strip=strip, axis=axis)
    arr = np.asarray(Image.open(path).convert("RGB")).astype(int)
    assert arr.shape == (h, w, 3)
    panel = h - strip - axis
    t = np.linspace(0, 1, w)
    expect = np.round(tf(t)[:, :3] * 255).astype(int)
    np.testing.assert_array_equal(arr[panel + strip // 2], expect)  # the colour strip, column by column
    for j in (10, 50, 90):  # the opacity curve: white at row (1 − alpha)·(panel − 1)
        y = int(round((1 - tf(t[j : j + 1])[0, 3]) * (panel - 1)))
        assert tuple(arr[y, j]) == (255, 255, 255)
    # histogram bars only over the two occupied bins: column 75 (t = 0.75) has a full bar, column 40 none
    assert tuple(arr[panel - 2, 75]) == (96, 96, 96) and tuple(arr[panel - 2, 40]) == (24, 24, 24)
