"""The synthesis pipeline and ``lfnet-synth`` end to end, on a tiny phantom."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from lfnet.cli.synth import synth
from lfnet.config.hydra import compose, run
from lfnet.learn.models import AngularEDSR
from lfnet.synthesis.pipeline import TIMING_KEYS, synthesise

from .conftest import smooth_random_volume

TINY = ["volume.shape=[24,24,24]", "camera.width=24", "camera.height=20", "camera.rows=3", "camera.cols=4"]


def test_synthesise_returns_light_field_disparity_and_timings(peaked_tf, small_camera):
    vol = smooth_random_volume()
    res = synthesise(vol, peaked_tf, small_camera)
    assert res.lightfield.shape == (9, 3, 8, 10) and res.disparity.shape == (1, 8, 10)
    assert set(res.timings) == set(TIMING_KEYS) and res.timings["cnn"] == 0.0
    assert all(v >= 0 for v in res.timings.values())
    # the reference view of the synthesised light field is the ray-cast reference view
    torch.testing.assert_close(res.lightfield[small_camera.reference_view], res.reference)
    # a model adds its residual (an untrained net changes the output but keeps it in [0, 1])
    net = AngularEDSR(grid=small_camera.grid)
    with_cnn = synthesise(vol, peaked_tf, small_camera, model=net)
    assert with_cnn.timings["cnn"] > 0 and not torch.equal(with_cnn.lightfield, res.lightfield)
    assert with_cnn.lightfield.min() >= 0 and with_cnn.lightfield.max() <= 1


def test_linear_depth_path_agrees_with_the_zbuffer_path(peaked_tf, small_camera):
    vol = smooth_random_volume()
    a = synthesise(vol, peaked_tf, small_camera, depth_path="zbuffer")
    b = synthesise(vol, peaked_tf, small_camera, depth_path="linear")
    torch.testing.assert_close(a.disparity, b.disparity, atol=1e-4, rtol=0)


def test_bad_heuristic():
    with pytest.raises(ValueError, match="unknown depth heuristic"):
        synthesise(smooth_random_volume(), None, None, heuristic="deepest")


def test_lfnet_synth_writes_every_output(tmp_path):
    cfg = compose("synth", [*TINY, f"out={tmp_path}", "exact=true"])
    summary = synth(cfg)
    names = {p.name for p in tmp_path.iterdir()}
    expected = {"views.png", "reference.png", "disparity.png", "quilt_qs4x3a1.2.png", "lightfield.npz", "views.gif",
                "timings.json", "groundtruth.png", "groundtruth.npz", "metrics.json"}  # fmt: skip
    assert expected <= names
    assert Image.open(tmp_path / "views.png").size == (4 * 24 + 3 * 2, 3 * 20 + 2 * 2)
    assert Image.open(tmp_path / "quilt_qs4x3a1.2.png").size == (4 * 24, 3 * 20)
    assert Image.open(tmp_path / "views.gif").n_frames == 2 * 12 - 2
    with np.load(tmp_path / "lightfield.npz") as z:
        assert z["lightfield"].shape == (12, 20, 24, 3) and z["lightfield"].dtype == np.uint8
        assert z["disparity"].shape == (1, 20, 24)
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert set(TIMING_KEYS) <= set(timings) and timings["full_render"] > 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    for m in ("psnr", "ssim"):
        assert set(metrics[m]) >= {"mean", "std", "per_view"} and len(metrics[m]["per_view"]) == 12
        assert metrics[m]["n"] == 11  # the reference view is excluded from the mean
    assert metrics["ssim"]["per_view"][metrics["reference_view"]] == pytest.approx(1.0, abs=1e-6)
    assert 0.0 < metrics["ssim"]["mean"] < 1.0 and metrics["speedup"] > 0
    assert summary["out"] == str(tmp_path)


@pytest.mark.parametrize(
    ("args", "message", "process"),
    [  # the first as the console script (a fresh process, its exit status); the others in-process, through the
        # entry point that the script calls (lfnet.config.hydra.run): the same exit code and stderr
        (["volume.path=/nonexistent/head.nii.gz"], "not found", True),
        (["tf.preset=bones"], "unknown transfer-function preset", False),
        (["camera.baseline=-0.1"], "baseline", False),
        (["camera.rows=0"], "rows", False),
        (["heuristic=deepest"], "unknown depth heuristic", False),
    ],
)
def test_lfnet_synth_bad_arguments_give_one_line_errors(tmp_path, capsys, args, message, process):
    argv = [*TINY, f"out={tmp_path}", *args]
    if process:
        proc = subprocess.run([sys.executable, "-m", "lfnet.cli.synth", *argv], capture_output=True, text=True,
                              timeout=300)  # fmt: skip
        code, stderr = proc.returncode, proc.stderr
    else:
        with pytest.raises(SystemExit) as exc:
            run(synth, "synth", argv)
        code, stderr = exc.value.code, capsys.readouterr().err
    assert code == 2, stderr
    err = [line for line in stderr.strip().splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("error:") and message in err[0], stderr
    assert "Traceback" not in stderr


def test_lfnet_synth_writes_viewer_tf_strip_and_volume_record(tmp_path):
    cfg = compose("synth", [*TINY, f"out={tmp_path}", "gif=false"])
    synth(cfg)
    assert (tmp_path / "viewer.html").read_text().count("data:image/png;base64,") == 12
    assert Image.open(tmp_path / "tf.png").size[0] > 0
    t = json.loads((tmp_path / "timings.json").read_text())
    assert t["volume"]["modality"] == "none"  # a phantom: nothing detected or mapped


def test_lfnet_synth_on_a_dicom_ct_folder_needs_no_options(tmp_path):
    from .test_dicom import write_series

    write_series(tmp_path / "ct")
    out = tmp_path / "out"
    cfg = compose("synth", [f"volume.path={tmp_path / 'ct'}", "camera.width=24", "camera.height=20", "camera.rows=3",
                            "camera.cols=3", f"out={out}", "gif=false"])  # fmt: skip
    summary = synth(cfg)
    t = json.loads((out / "timings.json").read_text())
    assert t["volume"]["modality"] == "CT" and t["volume"]["intensity"]["kind"] == "ct_window"
    assert summary["tf"] == "ct_skin"
    assert {"viewer.html", "tf.png", "views.png", "quilt_qs3x3a1.2.png"} <= {p.name for p in out.iterdir()}


@pytest.mark.slow  # the device preset is the device's own sweep: 48 views of 420×560 px (11 M rays), by nature
def test_display_preset_writes_the_device_quilt(tmp_path):
    cfg = compose("synth", ["volume.shape=[16,16,16]", "display=lkg_portrait", f"out={tmp_path}", "gif=false"])
    synth(cfg)
    q = Image.open(tmp_path / "quilt_qs8x6a0.75.png")
    assert q.size == (3360, 3360)
    side = json.loads((tmp_path / "quilt_qs8x6a0.75.png.json").read_text())
    assert side["quilt_settings"] == {"viewX": 8, "viewY": 6, "viewTotal": 48, "aspect": 0.75, "invertViews": False}
    lf = np.load(tmp_path / "lightfield.npz")
    assert tuple(lf["grid"]) == (1, 48)
