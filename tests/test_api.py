"""The public Python API (DESIGN §7, issue #32): the top level, volumes from arrays and images, and a synthesis result
that saves, shows and scores itself."""

from __future__ import annotations

import base64
import io
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

import lfnet
from lfnet.metrics import lightfield_scores
from lfnet.volume import Volume, load_volume

from .conftest import smooth_random_volume

ROOT = Path(__file__).resolve().parents[1]

PUBLIC = [
    "LightFieldCamera",
    "RenderResult",
    "RenderSettings",
    "SynthesisResult",
    "SynthesisSettings",
    "TransferFunction",
    "Volume",
    "lkg_camera",
    "load_volume",
    "render",
    "synthesise",
]


def tiny_camera(**kw) -> lfnet.LightFieldCamera:
    return lfnet.LightFieldCamera(**{"rows": 3, "cols": 3, "baseline": 0.03, "width": 16, "height": 16, **kw})


def raw_volume(shape=(16, 16, 16), seed=0) -> np.ndarray:
    """Raw intensities (not in [0, 1]) as a user would hold them."""
    return 40.0 + 900.0 * smooth_random_volume(shape, seed=seed).numpy().astype(np.float64)


@pytest.fixture(scope="module")
def scene():
    volume = Volume.from_array(raw_volume())
    tf = lfnet.TransferFunction.preset("mr_default")
    return volume, tf, tiny_camera()


@pytest.fixture(scope="module")
def result(scene):
    return lfnet.synthesise(*scene)


# ------------------------------------------------------------------------------------------------ the top level
def test_the_public_names_are_pinned():
    assert lfnet.__all__ == PUBLIC
    assert set(PUBLIC) <= set(dir(lfnet))
    namespace: dict = {}
    exec("from lfnet import *", namespace)
    assert {k for k in namespace if not k.startswith("__")} == set(PUBLIC)


def test_the_public_names_are_the_library_objects():
    from lfnet.camera import LightFieldCamera
    from lfnet.display.looking_glass import lkg_camera
    from lfnet.render import RenderResult, RenderSettings, render
    from lfnet.synthesis.pipeline import synthesise
    from lfnet.synthesis.result import SynthesisResult
    from lfnet.synthesis.settings import SynthesisSettings
    from lfnet.transfer import TransferFunction

    assert lfnet.Volume is Volume and lfnet.load_volume is load_volume
    assert lfnet.LightFieldCamera is LightFieldCamera and lfnet.TransferFunction is TransferFunction
    assert lfnet.synthesise is synthesise and lfnet.SynthesisSettings is SynthesisSettings
    assert lfnet.SynthesisResult is SynthesisResult and lfnet.RenderResult is RenderResult
    assert lfnet.RenderSettings is RenderSettings and lfnet.lkg_camera is lkg_camera
    # lfnet.render is the package and, called, the function (a submodule import cannot shadow the function)
    assert callable(lfnet.render) and lfnet.render.render is render
    assert "volume" in str(__import__("inspect").signature(lfnet.render))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        lfnet.nope  # noqa: B018


def test_import_lfnet_is_cheap_and_sets_passive_openmp_waiting():
    code = "import sys, os, lfnet; print('torch' in sys.modules, os.environ['OMP_WAIT_POLICY'])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == ["False", "PASSIVE"]


def test_the_top_level_render_renders(scene):
    volume, tf, camera = scene
    rr = lfnet.render(volume, tf, camera, views="reference")
    assert isinstance(rr, lfnet.RenderResult) and rr.rgb.shape == (1, 3, 16, 16)


@pytest.mark.parametrize("name", ["pipeline", "warp", "disparity", "models"])
def test_the_forwarding_modules_are_gone(name):
    assert not (ROOT / "lfnet" / f"{name}.py").exists() and not (ROOT / "lfnet" / name).exists()
    with pytest.raises(ModuleNotFoundError):
        __import__(f"lfnet.{name}")


# ----------------------------------------------------------------------------------------- volumes from arrays
def test_from_array_normalises_like_load_volume(tmp_path):
    raw = raw_volume((6, 7, 8))
    np.save(tmp_path / "v.npy", raw)
    loaded = load_volume(tmp_path / "v.npy")
    vol = Volume.from_array(raw, spacing=(2.0, 1.0, 1.0), name="mine")
    torch.testing.assert_close(vol.data, loaded.data, rtol=0, atol=0)
    assert vol.shape == (6, 7, 8) and vol.spacing == (2.0, 1.0, 1.0) and vol.name == "mine"
    assert vol.meta["modality"] == loaded.meta["modality"] == "unknown"
    assert vol.meta["intensity"] == loaded.meta["intensity"]
    assert float(vol.data.min()) == 0.0 and float(vol.data.max()) == 1.0


def test_from_array_takes_torch_tensors_and_keeps_their_device(device):
    raw = raw_volume((5, 6, 7))
    t = torch.as_tensor(raw, device=device).requires_grad_(True)
    vol = Volume.from_array(t)
    assert vol.data.device == t.device
    torch.testing.assert_close(vol.data.cpu(), Volume.from_array(raw).data, rtol=0, atol=0)


def test_from_array_modality_picks_the_mapping():
    hu = np.full((8, 8, 8), -1000.0)
    hu[2:6, 2:6, 2:6] = 1023.5
    detected = Volume.from_array(hu)
    assert detected.meta["modality"] == "CT" and detected.meta["intensity"].kind == "ct_window"
    assert float(detected.data.max()) == pytest.approx(0.5)
    forced_mr = Volume.from_array(hu, modality="mr")
    assert forced_mr.meta["modality"] == "MR" and forced_mr.meta["intensity"].kind == "percentile"
    assert float(forced_mr.data.max()) == 1.0
    ct = Volume.from_array(raw_volume((4, 4, 4)), modality="CT")
    assert ct.meta["intensity"].kind == "ct_window"


def test_from_array_without_normalising_keeps_the_values():
    data = smooth_random_volume((4, 5, 6)).numpy()
    vol = Volume.from_array(data, normalise=False, modality="MR")
    np.testing.assert_array_equal(vol.numpy(), data)
    assert vol.meta["modality"] == "MR" and vol.meta["intensity"].kind == "identity"
    with pytest.raises(ValueError, match=r"must lie in \[0, 1\]"):
        Volume.from_array(data * 2, normalise=False)


def test_from_array_replaces_nonfinite_voxels_as_load_volume_does():
    raw = raw_volume((4, 4, 4))
    raw[0, 0, 0] = np.nan
    vol = Volume.from_array(raw)
    assert vol.meta["nonfinite_voxels"] == 1 and float(vol.data[0, 0, 0]) == 0.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"array": np.zeros((8, 8))}, r"3-D array .* got shape \(8, 8\)"),
        ({"array": np.zeros((2, 8, 8, 8))}, r"3-D array .* got shape \(2, 8, 8, 8\)"),
        ({"array": np.zeros((1, 8, 8))}, r"at least 2 voxels"),
        ({"spacing": (1.0, float("nan"), 1.0)}, r"spacing must be three finite positive numbers"),
        ({"spacing": (1.0, float("inf"), 1.0)}, r"spacing must be three finite positive numbers"),
        ({"spacing": (1.0, 0.0, 1.0)}, r"spacing must be three finite positive numbers"),
        ({"spacing": (1.0, -2.0, 1.0)}, r"spacing must be three finite positive numbers"),
        ({"spacing": (1.0, 1.0)}, r"spacing must be three finite positive numbers"),
        ({"modality": "PET"}, r"unknown modality 'PET'; known: CT, MR"),
        ({"array": np.zeros((4, 4, 4), complex)}, r"not a real number type"),
        ({"array": np.array([[["a"] * 4] * 4] * 4)}, r"not a real number type"),
    ],
    ids="2d 4d thin nan-spacing inf-spacing zero-spacing negative-spacing two-spacings modality complex str".split(),
)
def test_from_array_rejects_bad_input_in_one_line(kwargs, match):
    kwargs = {"array": raw_volume((4, 4, 4)), **kwargs}
    with pytest.raises(ValueError, match=match) as info:
        Volume.from_array(**kwargs)
    assert "\n" not in str(info.value)


def test_from_array_takes_one_number_as_isotropic_spacing():
    assert Volume.from_array(raw_volume((4, 4, 4)), spacing=0.5).spacing == (0.5, 0.5, 0.5)


def test_nibabel_images_round_trip(tmp_path):
    nib = pytest.importorskip("nibabel")
    rng = np.random.default_rng(0)
    raw = rng.normal(100.0, 30.0, (6, 7, 8)).astype(np.float32)
    affine = np.diag([-0.8, 0.9, 2.0, 1.0])  # an LAS-ordered image: the reader must reorient it
    img = nib.Nifti1Image(raw, affine)
    nib.save(img, tmp_path / "v.nii.gz")
    from_file = load_volume(tmp_path / "v.nii.gz")
    for vol in (Volume.from_nibabel(img), Volume.from_nibabel(nib.load(tmp_path / "v.nii.gz")),
                Volume.from_array(img)):  # fmt: skip
        torch.testing.assert_close(vol.data, from_file.data, rtol=0, atol=0)
        assert vol.spacing == pytest.approx(from_file.spacing)
        assert vol.meta["intensity"] == from_file.meta["intensity"]
    assert from_file.shape == (7, 8, 6)  # world (z=A, y=S, x=L) from array (R, A, S)
    with pytest.raises(ValueError, match="3-D"):
        Volume.from_nibabel(nib.Nifti1Image(np.zeros((4, 4, 4, 2), np.float32), np.eye(4)))


class _FakeArrays(dict):
    @property
    def active_scalars(self):
        return next(iter(self.values()), None)


class FakeImageData:
    """What lfnet reads of a ``pyvista.ImageData``: point counts along x, y, z, spacing, scalars in VTK (x fastest)
    order and the direction matrix (columns: the world direction of the array axes i, j, k)."""

    def __init__(self, xyz: np.ndarray, spacing, direction=None, cells: bool = False):
        self.dimensions = tuple(n + 1 for n in xyz.shape) if cells else xyz.shape
        self.spacing = tuple(spacing)
        self.direction_matrix = np.eye(3) if direction is None else np.asarray(direction)
        flat = xyz.reshape(-1, order="F")
        self.point_data = _FakeArrays() if cells else _FakeArrays(density=flat)
        self.cell_data = _FakeArrays(density=flat) if cells else _FakeArrays()


def test_from_pyvista_maps_vtk_axes_to_lfnet_axes():
    xyz = raw_volume((5, 6, 7))  # indexed [x, y, z]
    zyx = np.transpose(xyz, (2, 1, 0))
    expected = Volume.from_array(zyx, spacing=(3.0, 2.0, 1.0))
    for grid in (FakeImageData(xyz, (1.0, 2.0, 3.0)), FakeImageData(xyz, (1.0, 2.0, 3.0), cells=True)):
        vol = Volume.from_pyvista(grid)
        torch.testing.assert_close(vol.data, expected.data, rtol=0, atol=0)
        assert vol.spacing == (3.0, 2.0, 1.0)
    # an image whose i axis points along -x: flipped back
    flipped = FakeImageData(xyz[::-1].copy(), (1.0, 2.0, 3.0), direction=np.diag([-1.0, 1.0, 1.0]))
    torch.testing.assert_close(Volume.from_pyvista(flipped).data, expected.data, rtol=0, atol=0)
    with pytest.raises(ValueError, match="rotated"):
        c, s = np.cos(0.3), np.sin(0.3)
        Volume.from_pyvista(FakeImageData(xyz, (1, 1, 1), direction=[[c, -s, 0], [s, c, 0], [0, 0, 1]]))


def test_from_pyvista_with_pyvista():
    pv = pytest.importorskip("pyvista")
    xyz = raw_volume((5, 6, 7))
    grid = pv.ImageData(dimensions=xyz.shape, spacing=(1.0, 2.0, 3.0))
    grid.point_data["density"] = xyz.reshape(-1, order="F")
    vol = Volume.from_array(grid)
    expected = Volume.from_array(np.transpose(xyz, (2, 1, 0)), spacing=(3.0, 2.0, 1.0))
    torch.testing.assert_close(vol.data, expected.data, rtol=0, atol=0)


# ------------------------------------------------------------------------------------------------ the user story
def _readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Python API", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_readme_example_is_six_lines_and_runs(tmp_path, monkeypatch):
    """The README's code as written, on a 16³ volume, with its camera shrunk to 3×3 views of 16² pixels (at 8×8 views
    of 256², writing the PNGs alone takes 20 s on 2 cores)."""
    code = _readme_example()
    lines = [line for line in code.splitlines() if line.strip()]
    assert len(lines) <= 6, code
    monkeypatch.chdir(tmp_path)
    np.save(tmp_path / "head.npy", raw_volume())
    shrunk = tiny_camera(baseline=0.006)  # the default baseline, as in the README
    monkeypatch.setattr(lfnet, "LightFieldCamera", lambda **kw: shrunk)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    res = namespace["result"]
    assert isinstance(res, lfnet.SynthesisResult)
    assert {"views.png", "viewer.html", "lightfield.npz", "timings.json", "tf.png"} <= {
        p.name for p in (tmp_path / "out").iterdir()
    }
    assert "<iframe" in res._repr_html_()


def test_numpy_volume_to_a_saved_and_shown_light_field(tmp_path):
    """The user story in the lines a user writes."""
    volume = lfnet.Volume.from_array(raw_volume(), spacing=(1.0, 1.0, 1.0))
    camera = lfnet.LightFieldCamera(rows=3, cols=3, width=16, height=16)
    result = lfnet.synthesise(volume, lfnet.TransferFunction.preset("mr_default"), camera)
    files = result.save(tmp_path)
    html = result._repr_html_()
    assert all(p.is_file() and p.parent == tmp_path for p in files)
    assert result.camera is camera and len(re.findall("data:image/png;base64,", html)) == 9


# ------------------------------------------------------------------------------------------------ the result
def test_the_result_knows_its_scene(scene, result):
    volume, tf, camera = scene
    assert result.camera is camera and result.tf is tf and result.volume is volume
    multi = lfnet.synthesise(volume, tf, camera, references=2)
    assert multi.camera is camera and multi.tf is tf and multi.volume is volume
    assert "3×3 views of 16×16 px" in repr(result)


def test_views_and_quilt_are_uint8_arrays(result, tmp_path):
    views, q = result.views(), result.quilt()
    assert views.shape == (9, 16, 16, 3) and views.dtype == np.uint8
    assert q.shape == (48, 48, 3) and q.dtype == np.uint8
    result.save(tmp_path, gif=False)
    with np.load(tmp_path / "lightfield.npz") as z:
        np.testing.assert_array_equal(views, z["lightfield"])
    np.testing.assert_array_equal(q, np.asarray(Image.open(tmp_path / "quilt_qs3x3a1.png")))
    # quilt tile 0 is view 0 at the bottom left
    np.testing.assert_array_equal(q[32:, :16], views[0])
    assert result.quilt(image=True).size == (48, 48) and result.views(image=True)[4].size == (16, 16)


def test_metrics_against_the_exact_light_field(scene, result):
    volume, tf, camera = scene
    truth = lfnet.render(volume, tf, camera, views="all")
    scores = result.metrics(truth)
    expected = lightfield_scores(result.lightfield.cpu(), truth.rgb.cpu(), camera.reference_view)
    assert scores["psnr"] == expected["psnr"] and scores["ssim"] == expected["ssim"]
    assert scores["psnr"]["n"] == 8 and scores["psnr"]["per_view"][camera.reference_view] is None  # lossless
    from_uint8 = result.metrics(np.stack([np.asarray(v) for v in _uint8(truth.rgb)]))
    assert from_uint8["psnr"]["mean"] == pytest.approx(scores["psnr"]["mean"], abs=0.5)
    with pytest.raises(ValueError, match=r"\[9, 3, 16, 16\]"):
        result.metrics(truth.rgb[:4])


def _uint8(lf: torch.Tensor) -> np.ndarray:
    return lf.clamp(0, 1).mul(255).round().to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy()


def test_repr_html_is_self_contained_and_holds_the_views(result):
    html = result._repr_html_()
    assert "http://" not in html and "https://" not in html and "<link" not in html
    assert html.startswith("<iframe") and "srcdoc=" in html
    assert "LFPick" in html  # the viewer's own view-picking script, inlined
    views = result.views()
    uris = re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", html)
    assert len(uris) == 9
    for i, uri in enumerate(uris):
        np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(base64.b64decode(uri))).convert("RGB")),
                                      views[i])  # fmt: skip


# ------------------------------------------------------------------------------------- save = what lfnet-synth writes
def test_save_writes_the_files_of_lfnet_synth_byte_for_byte(tmp_path):
    from lfnet.cli.synth import synth
    from lfnet.config.hydra import compose
    from lfnet.config.scene import build_camera, build_synthesis

    np.save(tmp_path / "vol.npy", raw_volume())
    by_command, by_python = tmp_path / "command", tmp_path / "python"
    cfg = compose("synth", [f"volume.path={tmp_path / 'vol.npy'}", "camera.width=16", "camera.height=16",
                            "camera.rows=3", "camera.cols=3", f"out={by_command}", "exact=true"])  # fmt: skip
    synth(cfg)

    volume = lfnet.Volume.from_array(np.load(tmp_path / "vol.npy"))
    tf, camera = lfnet.TransferFunction.preset("mr_default"), build_camera(cfg["camera"])
    res = lfnet.synthesise(volume, tf, camera, settings=build_synthesis(cfg))
    truth = lfnet.render(volume, tf, camera, views="all", settings=build_synthesis(cfg).render)
    files = res.save(by_python, ground_truth=truth)

    names = {p.name for p in by_command.iterdir()}
    assert names == {p.name for p in by_python.iterdir()} == {p.name for p in files}
    assert {"views.png", "reference.png", "disparity.png", "quilt_qs3x3a1.png", "views.gif", "viewer.html",
            "tf.png", "lightfield.npz", "timings.json", "groundtruth.png", "groundtruth.npz",
            "metrics.json"} <= names  # fmt: skip
    for name in names - {"lightfield.npz", "groundtruth.npz", "timings.json", "metrics.json"}:
        assert (by_command / name).read_bytes() == (by_python / name).read_bytes(), name
    for name in ("lightfield.npz", "groundtruth.npz"):  # zip members carry their write time
        with np.load(by_command / name) as a, np.load(by_python / name) as b:
            assert a.files == b.files
            for key in a.files:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}:{key}")
    command_t, python_t = (json.loads((d / "timings.json").read_text()) for d in (by_command, by_python))
    assert set(python_t) <= set(command_t)
    for key in ("depth_path", "volume", "references", "layer_count", "recast_fraction", "device"):
        assert python_t[key] == command_t[key], key
    command_m, python_m = (json.loads((d / "metrics.json").read_text()) for d in (by_command, by_python))
    assert set(command_m) == set(python_m)
    for key in ("psnr", "ssim", "reference_view", "grid", "recast_fraction"):
        assert python_m[key] == command_m[key], key
    assert python_m["speedup"] is None and command_m["speedup"] > 0


def test_save_takes_the_display_quilt_and_another_camera(scene, tmp_path):
    volume, tf, _ = scene
    camera = lfnet.lkg_camera("lkg_portrait", scale=0.05)
    res = lfnet.synthesise(volume, tf, camera)
    res.save(tmp_path, display="lkg_portrait", gif=False)
    assert {"quilt_qs8x6a0.75.png", "quilt_qs8x6a0.75.png.json"} <= {p.name for p in tmp_path.iterdir()}
    with pytest.raises(ValueError, match="camera"):
        res.save(tmp_path / "x", camera=tiny_camera())


@pytest.mark.slow
def test_repr_html_drags_through_the_views_in_headless_chromium(result, tmp_path):
    """Two results in one page (as in a notebook): each frame decodes its views, starts at the reference view and
    moves one column per grid step dragged, without touching the other (a browser start takes seconds)."""
    from selenium.webdriver.common.action_chains import ActionChains

    from .browser import chromium

    page = tmp_path / "notebook.html"
    page.write_text(f"<!DOCTYPE html><html><body>{result._repr_html_()}{result._repr_html_()}</body></html>")
    with chromium(window=(900, 1200), screenshot_on_failure=tmp_path / "notebook.png") as drv:
        drv.get(page.as_uri())
        frames = drv.find_elements("tag name", "iframe")
        assert len(frames) == 2
        for frame in frames:
            drv.switch_to.frame(frame)
            for _ in range(100):
                if drv.execute_script("return !!(window.lfViewer && window.lfViewer.ready)"):
                    break
                time.sleep(0.05)
            else:
                pytest.fail("the notebook frame did not finish decoding its views")
            assert drv.execute_script("return window.lfViewer.view") == 4
            fits = "const e = document.documentElement; return [e.scrollWidth, e.scrollHeight, innerWidth, innerHeight]"
            sw, sh, w, h = drv.execute_script(fits)
            assert sw <= w and sh <= h, (sw, sh, w, h)  # no scroll bars: the frame holds the page
            drv.switch_to.default_content()
        drv.switch_to.frame(frames[0])
        canvas = drv.find_element("id", "lf")
        assert canvas.size["width"] == 320  # 16 px views drawn 20× (pixelated)
        ActionChains(drv).move_to_element(canvas).click_and_hold().move_by_offset(120, 0).release().perform()
        assert drv.execute_script("return window.lfViewer.view") == 5
        drv.switch_to.default_content()
        drv.switch_to.frame(frames[1])
        assert drv.execute_script("return window.lfViewer.view") == 4
