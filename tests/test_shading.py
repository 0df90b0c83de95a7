"""Shading on the surface: the centroid table against quadrature, the regula-falsi shading point against the data's
own crossing, the gradient estimators against analytic normals, and lit coarse renders against a fine one."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.render import Shading, render
from lfnet.render._kernels import trilinear
from lfnet.render.preintegration import _constant_centroid, preintegration_centroid
from lfnet.render.shading import SURFACE_MIN_ALPHA, SURFACE_MIN_DV, gradient_volume, shading_fraction
from lfnet.transfer import TransferFunction, correct_opacity
from lfnet.volume import Volume

BACKENDS = ["numba", "torch"]


def step_tf(level=0.5) -> TransferFunction:
    """White, transparent below ``level`` and opaque (α = 1 per voxel) above: a surface at ``level``."""
    rgba = [(1, 1, 1, 0), (1, 1, 1, 0), (1, 1, 1, 1), (1, 1, 1, 1)]
    return TransferFunction.from_points([0.0, level, level, 1.0], rgba)


def sphere(n=48, radius=0.33, edge_vox=2.0) -> Volume:
    """0.5 on a sphere, rising inwards across ``edge_vox`` voxels: a sharp, anti-aliased edge."""
    z, y, x = np.meshgrid(*[np.linspace(-0.5, 0.5, n)] * 3, indexing="ij")
    sdf = np.sqrt(x**2 + y**2 + z**2) - radius
    return Volume(np.clip(0.5 - sdf * (n - 1) / edge_vox, 0.0, 1.0).astype(np.float32), name="sphere")


def centroid_quadrature(tf, front, back, length, n=20000) -> float:
    u = (np.arange(n) + 0.5) / n
    a = np.minimum(tf(front + u * (back - front))[:, 3], 1.0)
    with np.errstate(divide="ignore"):
        d = np.minimum(-np.log1p(-a), 2000.0) * length / n
    w = np.exp(-(np.cumsum(d) - d)) * -np.expm1(-d)
    return float((w * u).sum() / w.sum()) if w.sum() > 1e-12 else 0.5


# ---------------------------------------------------------------------- the centroid table
@pytest.mark.parametrize("length", [0.05, 0.5, 4.0])
def test_centroid_table_equals_direct_quadrature(peaked_tf, length):
    n = 64
    cent = preintegration_centroid(peaked_tf, length, n)
    assert cent.shape == (n, n) and cent.dtype == np.float32
    rng = np.random.default_rng(1)
    pairs = [(i, j) for i, j in rng.integers(0, n, (40, 2)) if i != j] + [(0, n - 1), (n - 1, 0), (30, 31)]
    for i, j in pairs:
        expect = centroid_quadrature(peaked_tf, i / (n - 1), j / (n - 1), length)
        assert cent[i, j] == pytest.approx(expect, abs=2e-4), (i, j)


def test_centroid_of_a_constant_slab_is_analytic():
    a = np.array([0.0, 1e-7, 0.3, 0.9, 1.0 - 1e-9])
    x = -np.log1p(-a[2:])
    np.testing.assert_allclose(_constant_centroid(a)[2:], 1 / x - (1 - a[2:]) / a[2:], rtol=1e-12)
    np.testing.assert_allclose(_constant_centroid(a)[:2], 0.5, atol=1e-7)
    tf = TransferFunction.from_points([0, 1], [(1, 1, 1, 0.4)] * 2)
    cent = preintegration_centroid(tf, 3.0, 9)
    want = _constant_centroid(correct_opacity(np.array(0.4), 3.0, 1.0))
    np.testing.assert_allclose(cent, want, atol=2e-4)  # every segment of a constant TF is a constant slab


def test_a_steep_crossing_is_shaded_where_it_absorbs():
    """Value 0 → 1 along the slab, opaque from 0.5 on: the light is absorbed right behind the middle."""
    cent = preintegration_centroid(step_tf(), 40.0, 65)
    assert cent[0, 64] == pytest.approx(0.5, abs=0.02) and cent[0, 64] > 0.5
    assert cent[64, 0] == pytest.approx(0.0, abs=0.02)  # descending: opaque from the front
    assert cent[0, 16] == 0.5  # transparent all along


# ---------------------------------------------------------------------- the shading point
def _ray_volume(profile: np.ndarray) -> np.ndarray:
    """A volume that varies along z only, ``profile`` its voxel values along z."""
    n = len(profile)
    return np.ascontiguousarray(np.broadcast_to(profile[:, None, None], (n, 4, 4)).astype(np.float32))


@pytest.mark.parametrize("steps", [1, 2, 4])
def test_regula_falsi_moves_the_shading_point_onto_the_datas_crossing(steps):
    """A step profile 0, 0, 1, 1, 1, 1 (trilinear: a one-voxel ramp) under a 4-voxel slab: the linear model
    puts 0.5 in the slab's middle (z = 2.5), the data crosses it at z = 1.5."""
    vol = _ray_volume(np.array([0, 0, 1, 1, 1, 1], np.float32))
    cent = np.full((5, 5), 0.5, np.float32)  # the model's centroid: the middle (s* = 0.5)
    box_min, vpw = np.zeros(3), np.ones(3)
    # ray along +z through voxel column (1, 1), slab from z = 0.5 (value 0) to z = 4.5 (value 1)
    args = (1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.5, 4.5, steps, box_min, vpw, 4, 4, 6)
    u = shading_fraction(cent, vol, 1.0, 0.0, 1.0, 1.0, *args)
    z = 0.5 + 4.0 * u
    assert trilinear(vol, 1.0, 1.0, z) == pytest.approx(0.5, abs=1e-6)
    assert z == pytest.approx(1.5, abs=1e-6)
    assert shading_fraction(cent, vol, 1.0, 0.0, 1.0, 1.0, *args[:8], 0, *args[9:]) == 0.5  # no steps: the centroid


def test_smooth_linear_or_faint_slabs_keep_the_models_centroid():
    vol = _ray_volume(np.linspace(0.2, 0.7, 6).astype(np.float32))  # linear: the model is exact
    cent = np.full((5, 5), 0.3, np.float32)
    ray = (1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 4.0, 3, np.zeros(3), np.ones(3), 4, 4, 6)
    assert shading_fraction(cent, vol, 1.0, 0.3, 0.6, 1.0, *ray) == pytest.approx(0.3, abs=1e-6)
    step = _ray_volume(np.array([0, 0, 1, 1, 1, 1], np.float32))  # the steep profile of the test above
    flat = SURFACE_MIN_DV / 2  # end values this close: nothing is located
    assert shading_fraction(cent, step, 1.0, 0.3, 0.3 + flat, 1.0, *ray) == pytest.approx(0.3)
    faint = 0.5 * SURFACE_MIN_ALPHA  # too faint for its shading point to show
    assert shading_fraction(cent, step, 1.0, 0.0, 1.0, faint, *ray) == pytest.approx(0.3)
    assert shading_fraction(cent, step, 1.0, 0.0, 1.0, 1.0, *ray) != pytest.approx(0.3)


# ---------------------------------------------------------------------- gradients
def test_gradients_of_a_linear_field_are_exact_and_bad_kinds_fail():
    z, y, x = np.meshgrid(*[np.arange(6.0)] * 3, indexing="ij")
    data = torch.from_numpy(0.1 * x - 0.2 * y + 0.05 * z)
    for kind in ("central", "sobel"):
        g = gradient_volume(data, (2.0, 1.0, 0.5), kind)
        assert g.shape == (3, 6, 6, 6) and g.dtype == np.float32
        np.testing.assert_allclose(g[0], 0.2, atol=1e-6)  # per world unit: 0.1 per voxel of 0.5
        np.testing.assert_allclose(g[1], -0.2, atol=1e-6)
        np.testing.assert_allclose(g[2], 0.025, atol=1e-6)
    with pytest.raises(ValueError, match="gradient must be one of"):
        gradient_volume(data, (1.0, 1.0, 1.0), "cubic")


def _normal_error_deg(vol: Volume, kind: str, radius: float) -> float:
    """Mean angle between the trilinearly read gradient and the sphere's normal on the surface."""
    g = torch.from_numpy(gradient_volume(vol.data, vol.voxel_size_world, kind))[None]
    rng = np.random.default_rng(0)
    n = rng.normal(size=(2000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    pts = torch.from_numpy(radius * n * 2.0).float().view(1, -1, 1, 1, 3)  # world [−½, ½] → grid [−1, 1]
    gv = torch.nn.functional.grid_sample(g, pts, align_corners=True)[0, :, :, 0, 0].T.double().numpy()
    est = -gv / np.linalg.norm(gv, axis=1, keepdims=True)
    return float(np.degrees(np.arccos(np.clip((est * n).sum(1), -1, 1))).mean())


def test_sobel_gradient_halves_the_normal_error_on_a_sharp_sphere():
    vol = sphere(n=48, radius=0.33, edge_vox=2.0)
    central, sobel = _normal_error_deg(vol, "central", 0.33), _normal_error_deg(vol, "sobel", 0.33)
    # measured: 2.0° and 0.95° (central differences of a trilinear field see the voxel lattice)
    assert sobel < 0.6 * central and sobel < 1.3


# ---------------------------------------------------------------------- lit renders
def _cam(size=40) -> LightFieldCamera:
    return LightFieldCamera.looking_at_volume(distance=1.9, rows=1, cols=1, width=size, height=size, fov_deg=26.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_lit_sphere_at_two_voxels_is_close_to_the_fine_render(backend):
    """Ring amplitude at a 2-voxel step: the coarse lit render against the 1/16-voxel one. Shaded with the mean of
    its slab's end gradients (the code before issue #22, against its own reference) this scene gave 37.4 dB; at the
    centroid of each slab's absorption 56.2 dB, moved onto the surface 74.7 dB (both backends)."""
    vol, tf, cam = sphere(), step_tf(), _cam()
    u = vol.unit_distance
    ref = render(vol, tf, cam, views="reference", step=u / 16, early_termination=None, shading=Shading())
    res = render(vol, tf, cam, views="reference", step=2 * u, shading=Shading(), backend=backend)
    err = (res.rgb - ref.rgb).abs()
    mse = float((err**2).mean())
    assert 10 * np.log10(1 / mse) > 65.0
    flat = render(vol, tf, cam, views="reference", step=2 * u, shading=Shading(surface_steps=0), backend=backend)
    assert float(((flat.rgb - ref.rgb) ** 2).mean()) > mse  # the regula-falsi steps are what gets it there


@pytest.mark.parametrize(
    "shading", [Shading(gradient="central", surface_steps=0), Shading(gradient="central", surface_steps=3), Shading()]
)
def test_numba_and_torch_shade_slabs_alike(random_volume, peaked_tf, small_camera, shading):
    kw = dict(step=1.7 * random_volume.unit_distance, shading=shading, jitter=True)
    a = render(random_volume, peaked_tf, small_camera, backend="numba", **kw)
    b = render(random_volume, peaked_tf, small_camera, backend="torch", dtype="float64", **kw)
    torch.testing.assert_close(a.rgb, b.rgb, atol=1e-6, rtol=0)
    torch.testing.assert_close(a.alpha, b.alpha, atol=1e-6, rtol=0)


@pytest.mark.parametrize(("kw", "match"), [({"surface_steps": -1}, "surface_steps"), ({"surface_steps": 1.5},
                         "surface_steps"), ({"gradient": "cubic"}, "gradient must be")])  # fmt: skip
def test_bad_shading_settings_fail(kw, match):
    with pytest.raises(ValueError, match=match):
        Shading(**kw)


def test_the_shading_options_come_from_the_render_config():
    from lfnet.config.hydra import compose
    from lfnet.config.scene import build_settings

    s = build_settings(compose("synth", ["render.gradient=central", "render.surface_steps=0"]).render)
    assert (s.shading.gradient, s.shading.surface_steps) == ("central", 0)
    default = build_settings(compose("synth", []).render).shading
    assert (default.gradient, default.surface_steps) == ("sobel", 2)
