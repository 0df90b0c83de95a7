"""``lfnet-bench`` end to end on a tiny scene, and its helpers against known answers."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.cli.bench import bench
from lfnet.config.hydra import compose
from lfnet.evaluation.bench import nominal_samples_per_ray, plain_grid_sample_warp
from lfnet.synthesis.warp import warp_light_field
from lfnet.volume import Volume

HAS_VTK = importlib.util.find_spec("vtk") is not None


def test_plain_baseline_warp_equals_the_project_warp():
    g = torch.Generator().manual_seed(0)
    ref = torch.rand(1, 3, 20, 24, generator=g)
    d = torch.rand(1, 1, 20, 24, generator=g) * 2 - 0.5
    torch.testing.assert_close(
        plain_grid_sample_warp(ref, d, (3, 3)), warp_light_field(ref, d, (3, 3)), atol=2e-5, rtol=0
    )


def test_nominal_samples_of_the_axis_ray():
    vol = Volume(np.zeros((11, 5, 5), np.float32))  # z extent 1 (the longest side): box z in [-0.5, 0.5]
    cam = LightFieldCamera(rows=1, cols=1, width=1, height=1, eye=(0, 0, 2.0), near=1.0, far=3.0)
    # lattice t_k = k·0.1 inside t ∈ [1.5, 2.5]: k = 15 … 25 → 11 samples
    assert nominal_samples_per_ray(vol, cam, step=0.1) == pytest.approx(11.0)


@pytest.mark.parametrize("vtk", [False, pytest.param(True, marks=pytest.mark.skipif(not HAS_VTK, reason="no vtk"))])
def test_lfnet_bench_writes_the_contract_keys(tmp_path, vtk):
    cfg = compose(
        "bench",
        [f"out={tmp_path}", "only=head", "scenes.head.volume.shape=[24,24,24]", "camera.width=16", "camera.height=16",
         "camera.rows=3", "camera.cols=3", "step_voxels=[1.0]", "repeats=1", f"vtk={str(vtk).lower()}"],
    )  # fmt: skip
    bench(cfg)
    out = json.loads((tmp_path / "bench.json").read_text())
    for key in ("device", "threads", "config", "stages_ms", "speedup_no_cnn", "speedup_with_cnn",
                "marcher_effective_msamples_per_s", "warp_ms"):  # fmt: skip
        assert key in out, key
    assert set(out["stages_ms"]) >= {"render_reference", "depth_heuristic", "disparity", "warp", "cnn", "full_render"}
    assert out["config"]["grid"] == [3, 3] and out["config"]["size"] == [16, 16]
    s = out["stages_ms"]
    synth = s["render_reference"] + s["depth_heuristic"] + s["disparity"] + s["warp"]
    assert out["speedup_no_cnn"] == pytest.approx(s["full_render"] / synth)
    if vtk:
        if "vtk_error" in out:
            pytest.skip(f"VTK could not render here: {out['vtk_error']}")
        for key in ("vtk_view_ms", "vtk_lightfield_ms", "vtk_psnr", "speedup_vs_vtk"):
            assert key in out, key
        assert out["vtk_psnr"] > 35.0  # the two renderers agree
