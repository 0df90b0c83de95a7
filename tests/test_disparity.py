"""Depth → disparity (paper eqs. 1–3), and the precision sweep of the Z-buffer path."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.synthesis.disparity import (
    DISPARITY_TOLERANCE_PX,
    choose_depth_path,
    eye_to_disparity,
    roundtrip_disparity_error,
    sensor_width,
    zbuffer_to_disparity,
    zbuffer_to_eye,
)


def camera(**kw) -> LightFieldCamera:
    base = dict(rows=8, cols=8, baseline=0.01, fov_deg=30.0, width=256, height=256, near=1.2, far=3.2, eye=(0, 0, 2.2))
    return LightFieldCamera(**{**base, **kw})


def test_zbuffer_round_trip_and_end_points():
    cam = camera()
    z = torch.linspace(cam.near, cam.far, 101, dtype=torch.float64)
    zb = cam.eye_to_zbuffer(z)
    assert zb[0] == 0.0 and zb[-1] == 1.0
    torch.testing.assert_close(zbuffer_to_eye(zb, cam.near, cam.far), z, rtol=1e-12, atol=0)


def test_zbuffer_matches_the_projection_matrix():
    cam = camera(eye=(0.3, -0.2, 2.0))
    P, Vm = cam.projection_matrix(), cam.view_matrix()
    p_world = np.array([0.1, 0.2, -0.3, 1.0])
    clip = P @ (Vm @ p_world)
    z_ndc = clip[2] / clip[3]
    z_eye = -(Vm @ p_world)[2]
    assert float(cam.eye_to_zbuffer(np.array(z_eye))) == pytest.approx((z_ndc + 1) / 2, abs=1e-12)


def test_disparity_formula_by_hand():
    cam = camera(baseline=0.02, width=200)
    # d_p = B·f/Z_e · W_p / (2·f·tan(θx/2)); f cancels
    z = 2.0
    expected = 0.02 / z * 200 / (2 * math.tan(math.radians(cam.fov_x_deg) / 2))
    assert float(eye_to_disparity(torch.tensor(z, dtype=torch.float64), cam)) == pytest.approx(expected, rel=1e-12)
    assert float(eye_to_disparity(torch.tensor(z), cam, focal_length=0.035)) == pytest.approx(expected, rel=1e-6)
    # with an explicit sensor width the real-unit formula is used as is
    wr = sensor_width(0.035, cam.fov_x_deg)
    assert float(eye_to_disparity(z, cam, focal_length=0.035, sensor_width_real=wr)) == pytest.approx(expected)
    assert cam.focal_px * 0.02 / z == pytest.approx(expected)


def test_background_gives_far_plane_disparity_never_inf():
    cam = camera()
    d = zbuffer_to_disparity(torch.ones(4, 4), cam)
    assert torch.isfinite(d).all()
    torch.testing.assert_close(d, eye_to_disparity(torch.full((4, 4), cam.far), cam))
    # float16 Z-buffers of exactly 1 too
    assert torch.isfinite(zbuffer_to_disparity(torch.ones(3, dtype=torch.float16), cam)).all()


def test_zero_baseline_gives_zero_disparity():
    cam = camera(baseline=0.0)
    assert torch.all(zbuffer_to_disparity(torch.rand(8, 8), cam) == 0)
    assert torch.all(zbuffer_to_disparity(torch.rand(8, 8), cam.with_(convergence=2.0)) == 0)


def test_sheared_views_give_negative_disparity_behind_convergence():
    cam = camera(convergence=2.2)
    d = eye_to_disparity(torch.tensor([1.5, 2.2, 3.0], dtype=torch.float64), cam)
    assert d[0] > 0 and abs(d[1]) < 1e-12 and d[2] < 0


# ---------------------------------------------------------------------- the precision sweep
OBJECT_DISTANCE = 2.0
NEAR_FACTORS = [1e-4, 1e-3, 1e-2, 0.1, 0.5, 0.7, 10.0]
FAR_RATIOS = [2.0, 10.0, 1e2, 1e3, 1e4, 1e6]
OBJECT_RANGE = (OBJECT_DISTANCE - 0.5, OBJECT_DISTANCE + 0.5)


def sweep_camera(near_factor: float, far_ratio: float) -> LightFieldCamera:
    near = near_factor * OBJECT_DISTANCE
    return camera(near=near, far=near * far_ratio)


def is_sane(near_factor: float, far_ratio: float, dtype: torch.dtype) -> bool:
    """Configurations where the Z-buffer path must hold the tolerance (see docs/conventions.md)."""
    near = near_factor * OBJECT_DISTANCE
    if not (near <= OBJECT_RANGE[0] and near * far_ratio >= OBJECT_RANGE[1]):
        return False  # the object is clipped: no Z-buffer can represent it
    if dtype == torch.float32:
        return near_factor >= 1e-3
    return near_factor >= 0.5 and far_ratio <= 10.0  # float16 keeps 11 bits: only a tight frustum


@pytest.mark.parametrize("dtype", [torch.float32, torch.float16])
@pytest.mark.parametrize("near_factor", NEAR_FACTORS)
@pytest.mark.parametrize("far_ratio", FAR_RATIOS)
def test_zbuffer_precision_sweep(dtype, near_factor, far_ratio):
    cam = sweep_camera(near_factor, far_ratio)
    err_z = roundtrip_disparity_error(cam, dtype, OBJECT_RANGE, path="zbuffer")
    err_lin = roundtrip_disparity_error(cam, dtype, OBJECT_RANGE, path="linear")
    if is_sane(near_factor, far_ratio, dtype):
        assert err_z < DISPARITY_TOLERANCE_PX
    # whatever the configuration, the code's choice keeps the error within the tolerance
    with pytest.warns(RuntimeWarning, match="linear eye depth") if err_z > DISPARITY_TOLERANCE_PX else _no_warning():
        path = choose_depth_path(cam, dtype, OBJECT_RANGE)
    assert path == ("zbuffer" if err_z <= DISPARITY_TOLERANCE_PX else "linear")
    chosen = err_z if path == "zbuffer" else err_lin
    assert chosen < DISPARITY_TOLERANCE_PX


class _no_warning:
    def __enter__(self):
        import warnings

        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        warnings.simplefilter("error")

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)


def test_precision_collapses_where_expected():
    """The sweep is not vacuous: far-away near planes and float16 really break the Z-buffer path."""
    assert roundtrip_disparity_error(sweep_camera(1e-4, 1e6), torch.float16, OBJECT_RANGE) > 1.0
    assert roundtrip_disparity_error(sweep_camera(1e-4, 1e2), torch.float32, OBJECT_RANGE) > 1e-3
    assert roundtrip_disparity_error(sweep_camera(0.5, 10), torch.float32, OBJECT_RANGE) < 1e-4
