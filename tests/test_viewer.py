"""viewer.html: self-contained, exact views, shift-and-add refocus — and end to end in headless Chromium."""

from __future__ import annotations

import base64
import io
import json
import re
import time

import numpy as np
import pytest
import torch
from PIL import Image

from lfnet.display.viewer import shift_and_add, write_viewer

from .browser import chromium

GRID = (2, 3)


def random_lightfield(h=48, w=64, grid=GRID, seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(grid[0] * grid[1], 3, h, w, generator=g)


def page_config(path) -> dict:
    text = path.read_text()
    return json.loads(re.search(r"const cfg = (\{.*?\});\n", text, re.S).group(1))


def as_uint8(lf: torch.Tensor) -> np.ndarray:
    return lf.clamp(0, 1).mul(255).round().to(torch.uint8).permute(0, 2, 3, 1).numpy()


def test_viewer_is_self_contained_and_exact(tmp_path):
    lf = random_lightfield()
    disparity = torch.linspace(-2, 3, 48 * 64).view(1, 48, 64)
    path = write_viewer(lf, GRID, tmp_path / "out" / "viewer.html", disparity=disparity)
    text = path.read_text()
    assert "http://" not in text and "https://" not in text and "<link" not in text and 'src="' not in text
    cfg = page_config(path)
    assert (cfg["rows"], cfg["cols"], cfg["ref"]) == (2, 3, [1, 1])
    assert cfg["refocus"]["min"] < 0 < cfg["refocus"]["max"]
    views = as_uint8(lf)
    for i, uri in enumerate(cfg["views"]):
        png = base64.b64decode(uri.split(",", 1)[1])
        np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), views[i])
    no_slider = page_config(write_viewer(lf, GRID, tmp_path / "v2.html"))
    assert no_slider["refocus"] is None


def test_shift_and_add_focuses_a_plane_of_known_disparity():
    """Views made by the warp's convention, view(x) = ref(x + d·Δcol, y + d·Δrow), refocus to ref at s = d."""
    rng = np.random.default_rng(0)
    ref = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    d, rows, cols = 2, 3, 3
    views = []
    for r in range(rows):
        for c in range(cols):
            dr, dc = r - 1, c - 1
            ys = np.clip(np.arange(20) + d * dr, 0, 19)
            xs = np.clip(np.arange(30) + d * dc, 0, 29)
            views.append(ref[ys][:, xs])
    views = np.stack(views)
    out = shift_and_add(views, (rows, cols), float(d))
    np.testing.assert_array_equal(out[d:-d, d:-d], ref[d:-d, d:-d])  # interior: every view agrees exactly
    blurred = shift_and_add(views, (rows, cols), 0.0)
    assert np.abs(blurred[d:-d, d:-d].astype(int) - ref[d:-d, d:-d]).mean() > 20  # out of focus
    np.testing.assert_array_equal(shift_and_add(views[4:5], (1, 1), 5.0), views[4])
    with pytest.raises(ValueError, match="do not match the grid"):
        shift_and_add(views, (2, 3), 0.0)


# ------------------------------------------------------------------------------------ headless Chromium
_CANVAS = (
    "const c = document.getElementById('lf');"
    "return Array.from(c.getContext('2d').getImageData(0, 0, c.width, c.height).data);"
)


def _canvas_rgb(drv, h, w) -> np.ndarray:
    return np.asarray(drv.execute_script(_CANVAS), np.uint8).reshape(h, w, 4)[..., :3]


@pytest.mark.slow
def test_viewer_in_headless_chromium(tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    h, w = 48, 96
    lf = random_lightfield(h, w)
    disparity = torch.full((1, h, w), 1.5)
    path = write_viewer(lf, GRID, tmp_path / "viewer.html", disparity=disparity)
    views = as_uint8(lf)
    with chromium(screenshot_on_failure=tmp_path / "viewer.png") as drv:
        drv.get(path.resolve().as_uri())
        for _ in range(100):
            if drv.execute_script("return !!(window.lfViewer && window.lfViewer.ready)"):
                break
            time.sleep(0.05)
        else:
            pytest.fail("viewer.html did not finish decoding its views")
        view = drv.execute_script("return window.lfViewer.view")
        info = drv.find_element("id", "info")
        assert view == 4 and info.text == "view 4 / 6 (row 1, col 1)"
        np.testing.assert_array_equal(_canvas_rgb(drv, h, w), views[4])
        canvas = drv.find_element("id", "lf")
        # drag right by one grid step (96 px / 3 columns = 32 px): the next column
        ActionChains(drv).move_to_element(canvas).click_and_hold().move_by_offset(36, 0).release().perform()
        assert drv.execute_script("return window.lfViewer.view") == 5 and info.text == "view 5 / 6 (row 1, col 2)"
        np.testing.assert_array_equal(_canvas_rgb(drv, h, w), views[5])
        # drag left and up by two steps: row 0, column 0 (clamped)
        chain = ActionChains(drv).move_to_element_with_offset(canvas, 40, 10)  # offsets from the centre
        chain.click_and_hold().move_by_offset(-70, -30).release().perform()
        assert drv.execute_script("return document.body.dataset.view") == "0"
        np.testing.assert_array_equal(_canvas_rgb(drv, h, w), views[0])
        canvas.send_keys(Keys.ARROW_RIGHT)
        canvas.send_keys(Keys.ARROW_DOWN)
        assert info.text == "view 4 / 6 (row 1, col 1)"
        np.testing.assert_array_equal(_canvas_rgb(drv, h, w), views[4])
        # the refocus slider: shift-and-add at the slider's disparity, pixel for pixel as in numpy
        drv.execute_script(
            "const s = document.getElementById('refocus'); s.value = 1.5;s.dispatchEvent(new Event('input'));"
        )
        assert "refocused at 1.50" in info.text
        np.testing.assert_array_equal(_canvas_rgb(drv, h, w), shift_and_add(views, GRID, 1.5))
