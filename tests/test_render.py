"""The ray marcher against analytic answers, a slow loop reference, and itself across options.

Tests of the paper's point-sampling semantics (sample depths, the plain slow-loop reference) pass
``preintegrated=False`` explicitly; pre-integration has its own tests in ``test_preintegration.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.render import HEURISTICS, RenderSettings, Shading, render
from lfnet.render.prepare import brick_ranges
from lfnet.synthesis.disparity import zbuffer_to_eye
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

from .conftest import blob_volume, smooth_random_volume
from .reference_marcher import reference_render

BACKENDS = ["numba", "torch"]
# (backend, sampling dtype) → absolute tolerance for analytic answers; float32 cumulative products over
# hundreds of samples lose a few 1e-6
PRECISIONS = {("numba", "float32"): 2e-6, ("torch", "float32"): 2e-5, ("torch", "float64"): 1e-9}


def axis_camera(distance=2.0, size=1, **kw) -> LightFieldCamera:
    """A camera on +z looking down −z; with an odd image size the centre ray is the optical axis."""
    kw.setdefault("near", distance - 0.9)
    kw.setdefault("far", distance + 0.9)
    return LightFieldCamera(rows=1, cols=1, width=size, height=size, eye=(0, 0, distance), **kw)


def constant_tf(alpha: float) -> TransferFunction:
    return TransferFunction.from_points([0.0, 1.0], [(0.2, 0.6, 1.0, alpha)] * 2)


def res_step(volume) -> float:
    """The default step: half a voxel."""
    return 0.5 * volume.unit_distance


# ---------------------------------------------------------------------- analytic answers
@pytest.mark.parametrize(("backend", "dtype"), list(PRECISIONS))
@pytest.mark.parametrize("step_vox", [0.05, 0.37, 0.5, 1.0])
@pytest.mark.parametrize("alpha", [0.02, 0.3])
def test_homogeneous_slab_transmittance(backend, dtype, step_vox, alpha):
    tol = PRECISIONS[(backend, dtype)]
    vol = Volume(np.full((17, 9, 9), 0.5, np.float32), spacing=(1.0, 1.0, 1.0))  # z-extent 1, x/y 0.5
    cam = axis_camera(distance=2.0)
    step = step_vox * vol.unit_distance
    res = render(vol, constant_tf(alpha), cam, step=step, backend=backend, dtype=dtype, early_termination=None)
    # the lattice samples t_k = k·Δs inside the box z ∈ [−0.5, 0.5], i.e. t ∈ [1.5, 2.5]
    n = math.floor(2.5 / step + 1e-9) - math.ceil(1.5 / step - 1e-9) + 1
    expected = 1.0 - (1.0 - alpha) ** (n * step / vol.unit_distance)
    assert abs(n * step - 1.0) <= step + 1e-9  # the marched length is the slab thickness to one step
    assert res.alpha.item() == pytest.approx(expected, abs=max(tol, 1e-7))
    # colour of a homogeneous emitter: its colour times the opacity (results are float32: ≥ 1e-7)
    rgb = res.rgb[0, :, 0, 0].double().numpy()
    np.testing.assert_allclose(rgb, np.array([0.2, 0.6, 1.0]) * expected, atol=max(tol, 1e-7))


@pytest.mark.parametrize("backend", BACKENDS)
def test_opaque_half_space_depth_for_every_heuristic(backend):
    D = 21
    data = np.zeros((D, 8, 8), np.float32)
    data[:13] = 1.0  # opaque for array z index <= 12: its front face (towards +z) is between voxels 12 and 13
    vol = Volume(data)
    # step TF: opaque from intensity 0.5 on; the interpolated intensity crosses 0.5 half way between voxels
    tf = TransferFunction.from_points(
        [0.0, 0.5, 0.5 + 1 / 4096, 1.0], [(0, 0, 0, 0), (1, 1, 1, 0), (1, 1, 1, 1), (1, 1, 1, 1)]
    )
    cam = LightFieldCamera(rows=1, cols=1, width=5, height=5, fov_deg=10, eye=(0, 0, 2.0), near=1.0, far=3.0)
    step = 0.013
    res = render(vol, tf, cam, step=step, heuristics=HEURISTICS, backend=backend, lut_size=4097, preintegrated=False)
    z_face = -0.5 + 12.5 / (D - 1)  # world z of the 0.5 crossing
    rays = cam.rays("all", dtype=torch.float64)
    zpt = rays.z_per_t.numpy()
    t_face = (2.0 - z_face) / zpt  # distance along each ray to the plane
    k = np.ceil(t_face / step)
    z_expected = k * step * zpt  # eye depth of the first lattice sample behind the face
    zb_expected = cam.eye_to_zbuffer(z_expected).reshape(1, 1, 5, 5)
    for h in HEURISTICS:
        np.testing.assert_allclose(res.depth[h].numpy(), zb_expected, atol=1e-6, err_msg=h)
        # the Z-buffer round-trips to the eye depth
        ze = zbuffer_to_eye(res.depth[h].double(), cam.near, cam.far).numpy().reshape(-1)
        np.testing.assert_allclose(ze, z_expected, rtol=2e-6, err_msg=h)
    assert torch.all(res.alpha == 1.0)


# ---------------------------------------------------------------------- reference implementations
@pytest.mark.parametrize("backend", BACKENDS)
def test_marcher_equals_slow_loop_reference(backend, random_volume, peaked_tf, small_camera):
    cam = small_camera.with_(convergence=2.0)
    step = 0.7 * random_volume.unit_distance
    view = 2  # an off-centre view of the sheared grid
    res = render(random_volume, peaked_tf, cam, views=[view], step=step, backend=backend, dtype="float64",
                 early_termination=0.95, lut_size=4097, heuristics=("two_layer",), return_eye_depth=True,
                 preintegrated=False)  # fmt: skip
    rgb, alpha, depth = reference_render(random_volume, peaked_tf, cam, view, step, termination=0.95)
    assert alpha.max() > 0.3 and alpha.min() < 0.9  # the test data has structure
    np.testing.assert_allclose(res.alpha[0, 0].numpy(), alpha, atol=2e-6)
    np.testing.assert_allclose(res.rgb[0].permute(1, 2, 0).numpy(), rgb, atol=2e-6)
    expect = np.where(np.isinf(depth), cam.far, depth)
    np.testing.assert_allclose(res.eye_depth["two_layer"][0, 0].numpy(), expect, rtol=1e-6)


@pytest.mark.parametrize("shading", [None, Shading(), Shading(light=(0.3, 1.0, 0.5))])
def test_numba_kernel_equals_torch_path(random_volume, peaked_tf, small_camera, shading):
    kw = dict(heuristics=HEURISTICS, shading=shading, step=0.45 * random_volume.unit_distance, preintegrated=False)
    a = render(random_volume, peaked_tf, small_camera, backend="numba", **kw)
    b = render(random_volume, peaked_tf, small_camera, backend="torch", dtype="float64", **kw)
    c = render(random_volume, peaked_tf, small_camera, backend="torch", dtype="float32", **kw)
    assert a.rgb.shape == (9, 3, 8, 10)
    torch.testing.assert_close(a.rgb, b.rgb, atol=1e-6, rtol=0)
    torch.testing.assert_close(a.alpha, b.alpha, atol=1e-6, rtol=0)
    torch.testing.assert_close(a.rgb, c.rgb, atol=5e-5, rtol=0)  # float32 sampling
    for h in HEURISTICS:
        torch.testing.assert_close(a.depth[h], b.depth[h], atol=1e-6, rtol=0, msg=h)


# ---------------------------------------------------------------------- what the options may change
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("preintegrated", [False, True])
def test_empty_space_skipping_leaves_image_unchanged(backend, preintegrated, peaked_tf):
    vol = blob_volume()
    cam = LightFieldCamera(rows=2, cols=2, width=16, height=16, baseline=0.05, eye=(0.2, 0.1, 2.0), near=1.0, far=3.0)
    kw = dict(heuristics=HEURISTICS, early_termination=None, backend=backend, preintegrated=preintegrated)
    on = render(vol, peaked_tf, cam, empty_space_skipping=True, brick_size=4, **kw)
    off = render(vol, peaked_tf, cam, empty_space_skipping=False, **kw)
    torch.testing.assert_close(on.rgb, off.rgb, atol=1e-6, rtol=0)
    torch.testing.assert_close(on.alpha, off.alpha, atol=1e-6, rtol=0)
    for h in HEURISTICS:
        torch.testing.assert_close(on.depth[h], off.depth[h], atol=1e-6, rtol=0)
    if backend == "numba":  # skipping really skipped something
        assert on.samples < 0.6 * off.samples


def test_chunking_and_block_size_leave_image_unchanged(random_volume, peaked_tf, small_camera):
    kw = dict(heuristics=HEURISTICS, backend="torch", dtype="float64")
    big = render(random_volume, peaked_tf, small_camera, **kw)
    small = render(random_volume, peaked_tf, small_camera, memory_budget_mb=0.01, samples_per_block=5, **kw)
    torch.testing.assert_close(big.rgb, small.rgb, atol=1e-9, rtol=0)
    for h in HEURISTICS:
        torch.testing.assert_close(big.depth[h], small.depth[h], atol=1e-9, rtol=0)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("threshold", [0.9, 0.99])
def test_early_termination_bounded_by_the_light_it_drops(backend, threshold):
    vol = smooth_random_volume(seed=3)
    tf = TransferFunction.from_points([0, 0.3, 1], [(0, 0, 0, 0), (1, 0.8, 0.2, 0.5), (0.2, 0.4, 1, 1)])
    cam = LightFieldCamera(rows=2, cols=2, width=12, height=12, eye=(0, 0, 2.0), near=1.0, far=3.0)
    kw = dict(heuristics=("threshold", "two_layer", "first_hit"), backend=backend, background=(1.0, 1.0, 1.0))
    full = render(vol, tf, cam, early_termination=None, **kw)
    cut = render(vol, tf, cam, early_termination=threshold, **kw)
    diff = (full.rgb - cut.rgb).abs()
    assert diff.max() <= (1.0 - threshold) + 1e-6
    assert diff.max() > 0  # termination actually happened somewhere
    assert (full.alpha >= threshold).float().mean() > 0.5
    for h in kw["heuristics"]:  # thresholds below the termination opacity are not affected
        torch.testing.assert_close(full.depth[h], cut.depth[h], atol=1e-7, rtol=0)


# ---------------------------------------------------------------------- extremes
@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_volume_gives_background_and_far_depth(backend, random_volume, small_camera):
    tf = TransferFunction.from_points([0, 1], [(1, 1, 1, 0), (1, 1, 1, 0)])
    res = render(random_volume, tf, small_camera, heuristics=HEURISTICS, backend=backend, background=(0.1, 0.2, 0.3))
    assert torch.all(res.alpha == 0)
    torch.testing.assert_close(res.rgb, torch.tensor([0.1, 0.2, 0.3]).view(1, 3, 1, 1).expand_as(res.rgb))
    for h in HEURISTICS:
        assert torch.all(res.depth[h] == 1.0), h


@pytest.mark.parametrize("backend", BACKENDS)
def test_fully_opaque_volume(backend, random_volume):
    tf = TransferFunction.from_points([0, 1], [(0.5, 0.5, 0.5, 1), (0.5, 0.5, 0.5, 1)])
    cam = axis_camera(distance=2.0, size=3, fov_deg=5.0)
    res = render(random_volume, tf, cam, heuristics=HEURISTICS, backend=backend, preintegrated=False)
    assert torch.all(res.alpha == 1.0)
    torch.testing.assert_close(res.rgb, torch.full_like(res.rgb, 0.5))
    z_front = 2.0 - random_volume.extent[0] / 2  # eye depth of the box's front face
    rays = cam.rays("all", dtype=torch.float64)
    # every heuristic finds the first lattice sample behind the front face
    expected = torch.ceil(z_front / rays.z_per_t / res_step(random_volume)) * res_step(random_volume) * rays.z_per_t
    for h in HEURISTICS:
        ze = zbuffer_to_eye(res.depth[h].double(), cam.near, cam.far).reshape(-1)
        torch.testing.assert_close(ze, expected, atol=1e-6, rtol=0, msg=h)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("step_vox", [1e-3, 0.01, 1.0])
def test_step_sizes_from_tiny_to_one_voxel_stay_finite_and_consistent(backend, step_vox, peaked_tf):
    vol = smooth_random_volume(shape=(10, 10, 10), seed=1, coarse=4)
    cam = axis_camera(distance=2.0, size=3 if step_vox < 0.005 else 6, fov_deg=20.0)
    res = render(vol, peaked_tf, cam, heuristics=HEURISTICS, backend=backend, step=step_vox * vol.unit_distance,
                 early_termination=None)  # fmt: skip
    ref = render(vol, peaked_tf, cam, heuristics=HEURISTICS, backend=backend, step=0.5 * vol.unit_distance,
                 early_termination=None)  # fmt: skip
    assert torch.isfinite(res.rgb).all() and torch.isfinite(res.alpha).all()
    for h in HEURISTICS:
        assert torch.isfinite(res.depth[h]).all() and res.depth[h].min() >= 0 and res.depth[h].max() <= 1
    # opacity correction: the image converges as the step shrinks (differences are sampling error only)
    assert (res.alpha - ref.alpha).abs().max() < 0.1


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("grid", "size"), [((1, 1), (1, 1)), ((15, 15), (4, 3)), ((1, 1), (7, 5))])
def test_grid_and_image_extremes(backend, grid, size, random_volume, peaked_tf):
    cam = LightFieldCamera(rows=grid[0], cols=grid[1], width=size[0], height=size[1], baseline=0.01)
    res = render(random_volume, peaked_tf, cam, heuristics=HEURISTICS, backend=backend)
    assert res.rgb.shape == (grid[0] * grid[1], 3, size[1], size[0])
    assert torch.isfinite(res.rgb).all()
    assert all(torch.isfinite(d).all() for d in res.depth.values())


def test_half_precision_sampling_close_to_float32(random_volume, peaked_tf, small_camera):
    a = render(random_volume, peaked_tf, small_camera, backend="torch", dtype="float32")
    b = render(random_volume, peaked_tf, small_camera, backend="torch", dtype="bfloat16")
    assert (a.rgb - b.rgb).abs().mean() < 0.02


@pytest.mark.parametrize("preintegrated", [False, True])
def test_clip_plane_removes_the_front(random_volume, peaked_tf, preintegrated):
    vol = random_volume
    k0 = 11  # the clipping plane lies on the voxel plane z index 11: in front of it only voxels 12… are read
    z0 = -0.5 * vol.extent[0] + k0 * vol.voxel_size_world[0]
    cam = LightFieldCamera(rows=1, cols=1, width=8, height=8, eye=(0, 0, 2.0), near=1.0, far=3.0, clip_depth=2.0 - z0)
    clipped = render(vol, peaked_tf, cam, heuristics=HEURISTICS, preintegrated=preintegrated)
    assert clipped.alpha.max() > 0.3
    for h in HEURISTICS:
        ze = zbuffer_to_eye(clipped.depth[h].double(), cam.near, cam.far)
        assert ze.min() >= 2.0 - z0 - 1e-6, h
    # what lies in front of the plane does not leak in: changing it changes nothing
    data = vol.numpy().copy()
    data[k0 + 1 :] = 1.0
    again = render(Volume(data, spacing=vol.spacing), peaked_tf, cam, preintegrated=preintegrated)
    torch.testing.assert_close(again.rgb, clipped.rgb, atol=1e-6, rtol=0)


def test_bricks_cover_their_interpolation_footprint():
    data = torch.zeros(17, 17, 17)
    data[8, 8, 8] = 1.0  # a voxel on the shared face of bricks 0 and 1 along every axis
    lo, hi = brick_ranges(data, 8)
    assert hi.shape == lo.shape == (2, 2, 2)
    assert torch.all(hi == 1.0)  # every brick touching voxel 8 can see it
    assert torch.all(lo == 0.0)


# ---------------------------------------------------------------------- bad input
def test_unknown_heuristic_and_backend(random_volume, peaked_tf, small_camera):
    with pytest.raises(ValueError, match="unknown depth heuristic"):
        render(random_volume, peaked_tf, small_camera, heuristics=("deepest",))
    with pytest.raises(ValueError, match="backend"):
        render(random_volume, peaked_tf, small_camera, backend="opengl")
    with pytest.raises(ValueError, match="step"):
        RenderSettings(step=-1.0)
    with pytest.raises(ValueError, match="view indices"):
        render(random_volume, peaked_tf, small_camera, views=[99])


def test_numba_view_groups_within_a_memory_budget_leave_images_unchanged(random_volume, peaked_tf, small_camera):
    kw = dict(heuristics=HEURISTICS, backend="numba")
    whole = render(random_volume, peaked_tf, small_camera, **kw)
    grouped = render(random_volume, peaked_tf, small_camera, memory_budget_mb=0.002, **kw)  # one view per group
    torch.testing.assert_close(whole.rgb, grouped.rgb, atol=0, rtol=0)
    for h in HEURISTICS:
        torch.testing.assert_close(whole.depth[h], grouped.depth[h], atol=0, rtol=0)


# ---------------------------------------------------------------------- the torch marcher's parts alone
def test_torch_sampler_and_compositor_alone():
    from lfnet.render.torch_parts import LiveRays, composite_block, sample_block

    one = torch.ones(2, dtype=torch.float64)
    rays = LiveRays(idx=torch.arange(2), origins=torch.zeros(2, 3, dtype=torch.float64),
                    directions=torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], dtype=torch.float64),
                    z_per_t=one, k_cur=torch.tensor([3.0, 5.0], dtype=torch.float64),
                    k_last=torch.tensor([4.0, 9.0], dtype=torch.float64),
                    offset=torch.tensor([0.0, 0.25], dtype=torch.float64), t_lo=0 * one, t_hi=10 * one)  # fmt: skip
    pts = sample_block(rays, 3, 0.5, slabs=False)
    torch.testing.assert_close(pts.t, torch.tensor([[1.5, 2.0, 2.5], [2.625, 3.125, 3.625]], dtype=torch.float64))
    assert pts.valid.tolist() == [[True, True, False], [True, True, True]]
    assert pts.points.shape == (2, 3, 3) and float(pts.points[1, 0, 0]) == 2.625
    slabs = sample_block(rays, 3, 0.5, slabs=True)  # slab ends half a step either side of each sample
    torch.testing.assert_close(slabs.points[0, :, 2], torch.tensor([1.25, 1.75, 2.25, 2.75], dtype=torch.float64))
    # front to back: opacities 0.5, 0.5, 0.5 onto a ray already at 0.2, stopped at 0.8
    alpha = torch.full((1, 3), 0.5, dtype=torch.float64)
    colour = torch.tensor([[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]], dtype=torch.float64)
    comp = composite_block(torch.tensor([0.2], dtype=torch.float64), alpha, colour, torch.ones(1, 3, dtype=bool), 0.8)
    torch.testing.assert_close(comp.weight, torch.tensor([[0.4, 0.2, 0.0]], dtype=torch.float64))
    torch.testing.assert_close(comp.acc, torch.tensor([0.8], dtype=torch.float64))
    torch.testing.assert_close(comp.colour, torch.tensor([[0.4, 0.2, 0.0]], dtype=torch.float64))
    assert comp.keep.tolist() == [[True, True, False]] and comp.terminated.tolist() == [True]
