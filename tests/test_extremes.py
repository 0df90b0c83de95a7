"""Issue #21's table as a regression test: ``lfnet-synth`` at the extremes gives valid JSON (no NaN/Infinity), a
score that is ``null`` with its reason, a one-line refusal before the work, or a warning — each as the issue says.

Every row runs the real command (``lfnet.config.hydra.run`` over ``synth``, in this process) on a tiny phantom.
"""

from __future__ import annotations

import json
import time

import pytest
import torch

from lfnet.cli.synth import synth
from lfnet.config.hydra import run

TINY = ["volume.shape=[8,8,8]", "camera.width=16", "camera.height=16", "gif=false"]


def _strict(path) -> dict:
    """``path`` parsed as strict JSON: ``NaN``, ``Infinity`` and ``-Infinity`` are errors."""

    def refuse(name):
        raise AssertionError(f"{path.name} holds {name}")

    return json.loads(path.read_text(), parse_constant=refuse)


def _cli(args, capsys) -> tuple[int, str, str]:
    """Run ``lfnet-synth args`` as its console script does; returns (exit code, stdout, stderr)."""
    code = 0
    try:
        run(synth, "synth", args)
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def test_far_flat_wide_camera_writes_valid_json_with_psnr_null_identical(tmp_path, capsys):
    args = [*TINY, "camera.rows=3", "camera.cols=3", "exact=true", f"out={tmp_path}", "camera.distance=1e9",
            "camera.baseline=0", "camera.fov_deg=179.9"]  # fmt: skip
    code, out, err = _cli(args, capsys)
    assert code == 0, err
    metrics, timings = _strict(tmp_path / "metrics.json"), _strict(tmp_path / "timings.json")
    psnr = metrics["psnr"]
    assert psnr["mean"] is None and psnr["std"] is None and psnr["reason"] == "identical" and psnr["n"] == 0
    assert psnr["per_view"] == [None] * 9 and psnr["identical_views"] == list(range(9))
    assert metrics["ssim"]["mean"] == pytest.approx(1.0)
    assert "PSNR n/a (every view scored is identical to the ray cast)" in out and "nan" not in out.lower()
    assert any("field of view" in w and "180" in w for w in timings["warnings"])
    assert timings["estimate"]["samples_per_ray"] >= 1


def test_a_one_view_grid_has_no_views_to_score(tmp_path, capsys):
    code, out, err = _cli([*TINY, "camera.rows=1", "camera.cols=1", "exact=true", f"out={tmp_path}"], capsys)
    assert code == 0, err
    metrics = _strict(tmp_path / "metrics.json")
    for key in ("psnr", "ssim"):
        assert metrics[key]["mean"] is None and metrics[key]["reason"] == "no views besides the reference"
    assert out.count("n/a (no views besides the reference)") == 2  # PSNR and SSIM, in words
    _strict(tmp_path / "timings.json")


def test_a_tiny_step_is_refused_by_the_sample_budget_in_one_line(tmp_path, capsys):
    t0 = time.perf_counter()
    code, _out, err = _cli([*TINY, "exact=true", f"out={tmp_path}", "render.step=1e-6"], capsys)
    assert time.perf_counter() - t0 < 60  # refused before the work, not after it
    lines = _lines(err)
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("error: render.step=1e-06") and "samples per ray" in lines[0]
    assert "render.max_samples_per_ray=65536" in lines[0] and "raise render.step" in lines[0]
    assert not (tmp_path / "timings.json").exists()


def test_a_raised_sample_budget_lets_the_same_step_through_the_check():
    from lfnet.config.hydra import compose
    from lfnet.config.scene import build_settings

    cfg = compose("synth", [*TINY, "render.step=1e-6", "render.max_samples_per_ray=1e9"])
    assert build_settings(cfg["render"]).max_samples_per_ray == 10**9


def test_a_huge_image_is_refused_by_the_memory_estimate_in_one_line(tmp_path, capsys):
    args = [*TINY, "exact=true", f"out={tmp_path}", "render.step=100", "camera.width=40000", "camera.height=40000"]
    code, _out, err = _cli(args, capsys)
    lines = _lines(err)
    assert code == 2 and len(lines) == 1, err
    line = lines[0]
    assert line.startswith("error: this run needs about ") and " TB of memory (ground truth " in line
    assert "render.memory_fraction=0.8" in line and "lower exact=false or camera.width × camera.height" in line
    assert "Traceback" not in err


def test_views_that_miss_the_volume_and_an_eye_inside_it_warn_once(tmp_path, capsys):
    code, _out, err = _cli([*TINY, "camera.rows=3", "camera.cols=3", f"out={tmp_path / 'wide'}",
                           "camera.baseline=1e6"], capsys)  # fmt: skip
    assert code == 0, err
    warned = [line for line in _lines(err) if line.startswith("warning:")]
    recorded = _strict(tmp_path / "wide" / "timings.json")["warnings"]
    assert [f"warning: {w}" for w in recorded] == warned and len(set(warned)) == len(warned)
    assert any("8 of 9 views miss the volume entirely" in w for w in recorded)
    assert any("largest disparity" in w for w in recorded)
    # the pipeline's own warning (the Z-buffer too imprecise here) comes the same way: once, one line, recorded
    assert sum("Z-buffer disparity error" in w for w in recorded) == 1 and "RuntimeWarning" not in err

    code, _out, err = _cli([*TINY, "camera.rows=3", "camera.cols=3", f"out={tmp_path / 'inside'}",
                           "camera.distance=0.1"], capsys)  # fmt: skip
    assert code == 0, err
    recorded = _strict(tmp_path / "inside" / "timings.json")["warnings"]
    assert any("the reference eye inside the volume's box" in w for w in recorded)
    assert sum("warning:" in line for line in _lines(err)) == len(recorded)


def test_a_sound_run_has_no_warnings(tmp_path, capsys):
    code, _out, err = _cli([*TINY, "camera.rows=3", "camera.cols=3", f"out={tmp_path}"], capsys)
    assert code == 0, err
    assert _strict(tmp_path / "timings.json")["warnings"] == [] and "warning:" not in err


@pytest.mark.parametrize(
    ("exc", "asked"),
    [
        (
            RuntimeError(
                "[enforce fail at alloc_cpu.cpp:117] data. DefaultCPUAllocator: not enough memory: you tried "
                "to allocate 8400000000000 bytes."
            ),
            "8.4 TB",
        ),
        (MemoryError("Unable to allocate 1.2 TiB for an array with shape (40000, 40000, 64, 3)"), "1.2 TiB"),
    ],
)
def test_an_allocator_error_never_reaches_the_user_as_a_traceback(exc, asked, capsys):
    def task(cfg):
        raise exc

    code = None
    try:
        run(task, "synth", [*TINY])
    except SystemExit as e:
        code = e.code
    _out, err = capsys.readouterr()
    lines = _lines(err)
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: out of memory"), err
    assert "camera.width × camera.height" in lines[0] and "Traceback" not in err
    assert f"error: out of memory (an allocation of {asked}): " in lines[0]


def test_other_runtime_errors_are_not_mistaken_for_memory(capsys):
    def task(cfg):
        raise RuntimeError("a kernel bug")

    with pytest.raises(SystemExit) as exc:  # Hydra reports a bug with its traceback, as before
        run(task, "synth", [*TINY])
    err = capsys.readouterr().err
    assert exc.value.code == 1 and "a kernel bug" in err and "out of memory" not in err


def test_a_long_ground_truth_is_cast_under_a_progress_bar_and_equals_the_single_pass(capsys):
    from lfnet.config.hydra import compose
    from lfnet.config.scene import build_camera, build_settings, build_tf, build_volume
    from lfnet.render import render
    from lfnet.stability.progress import cast_all_views, is_long

    cfg = compose("synth", [*TINY, "camera.rows=2", "camera.cols=3", "render.jitter=true"])
    vol = build_volume(cfg["volume"])
    tf, cam, rs = build_tf(cfg["tf"], vol), build_camera(cfg["camera"]), build_settings(cfg["render"])
    assert not is_long(0.1, 6) and is_long(1.0, 6)  # 0.6 s: one pass; 6 s: the bar
    once = render(vol, tf, cam, views="all", settings=rs).rgb
    capsys.readouterr()
    grouped = cast_all_views(vol, tf, cam, rs, "cpu", seconds_per_view=10.0)  # a view per group under the bar
    err = capsys.readouterr().err
    assert torch.equal(grouped, once)  # views are independent (jitter too): the same image
    assert "ground truth:" in err and "/6 [" in err and "view/s" in err  # tqdm: count, elapsed<remaining, rate


def test_views_smaller_than_the_ssim_window_score_ssim_null_not_an_error(tmp_path, capsys):
    """Found by tests/test_properties.py: ``exact=true`` on 8×8 views failed after all the work (SSIM's window)."""
    args = ["volume.shape=[8,8,8]", "camera.width=8", "camera.height=6", "camera.rows=2", "camera.cols=2",
            "gif=false", "exact=true", f"out={tmp_path}"]  # fmt: skip
    code, out, err = _cli(args, capsys)
    assert code == 0, err
    ssim = _strict(tmp_path / "metrics.json")["ssim"]
    assert ssim["mean"] is None and ssim["per_view"] == [None] * 4
    assert ssim["reason"] == "views of 6×8 px are smaller than SSIM's 11×11 window"
    assert "SSIM n/a (views of 6×8 px are smaller than SSIM's 11×11 window)" in out
