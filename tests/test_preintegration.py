"""Pre-integrated segments and jittered lattices: the table against direct quadrature, the marchers against
analytic emission–absorption integrals, a slow loop reference and each other."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.render import HEURISTICS, RenderSettings, Shading, render
from lfnet.render.preintegration import TAU_CAP, preintegration_table, square_has_opacity
from lfnet.render.prepare import brick_ranges, jitter_offsets
from lfnet.transfer import TransferFunction, correct_opacity
from lfnet.volume import Volume

from .conftest import blob_volume, smooth_random_volume
from .reference_marcher import reference_render, slab_integral

BACKENDS = ["numba", "torch"]


def axis_camera(eye_z=2.0, size=1, **kw) -> LightFieldCamera:
    """A camera on the z axis looking at the origin; with an odd size the centre ray is the optical axis."""
    kw.setdefault("near", abs(eye_z) - 0.9)
    kw.setdefault("far", abs(eye_z) + 0.9)
    return LightFieldCamera(rows=1, cols=1, width=size, height=size, eye=(0, 0, eye_z), **kw)


def ramp_tf() -> TransferFunction:
    """Colour and opacity that both vary, with kinks and a narrow peak (0.6–0.66) that point samples
    straddle, and opacities low enough that the whole ramp shows."""
    return TransferFunction.from_points(
        [0.0, 0.3, 0.55, 0.6, 0.63, 0.66, 0.8, 1.0],
        [(0, 0, 0, 0), (1, 0, 0, 0.05), (1, 0.5, 0, 0.1), (1, 0.5, 0, 0.0), (0.2, 0.2, 1, 0.6), (0.2, 0.2, 1, 0.0),
         (0, 1, 0.5, 0.02), (0.2, 0.3, 1, 0.3)],
    )  # fmt: skip


# ---------------------------------------------------------------------- the table
@pytest.mark.parametrize("length", [0.05, 0.5, 4.0])
def test_table_equals_direct_quadrature_of_the_segment(peaked_tf, length):
    n = 64
    table = preintegration_table(peaked_tf, length, n)
    assert table.shape == (n, n, 4) and table.dtype == np.float32
    rng = np.random.default_rng(0)
    pairs = [(i, j) for i, j in rng.integers(0, n, (40, 2))] + [(0, n - 1), (n - 1, 0), (20, 21), (21, 20)]
    for i, j in pairs:
        c, a = slab_integral(peaked_tf, i / (n - 1), j / (n - 1), length, n=20000)
        # the table's midpoint rule over ~4096 sub-cells of [0, 1] against 20 000 pieces of this segment
        np.testing.assert_allclose(table[i, j, 3], a, atol=5e-6, err_msg=f"{i},{j}")
        np.testing.assert_allclose(table[i, j, :3], c, atol=5e-6, err_msg=f"{i},{j}")


def test_table_of_a_constant_tf_is_the_opacity_corrected_tf():
    tf = TransferFunction.from_points([0, 1], [(0.2, 0.6, 1.0, 0.3)] * 2)
    table = preintegration_table(tf, 0.7, 16)
    a = 1.0 - 0.7**0.7
    np.testing.assert_allclose(table[..., 3], a, rtol=1e-6)
    np.testing.assert_allclose(table[..., :3], np.broadcast_to(np.array([0.2, 0.6, 1.0]) * a, (16, 16, 3)), rtol=1e-6)


def test_table_diagonal_is_the_plain_sample_and_opacity_is_symmetric(peaked_tf):
    n = 33
    table = preintegration_table(peaked_tf, 0.5, n)
    nodes = peaked_tf(np.linspace(0, 1, n))
    a = correct_opacity(nodes[:, 3], 0.5, 1.0)
    np.testing.assert_allclose(np.diagonal(table[..., 3]), a, rtol=1e-6)
    np.testing.assert_allclose(np.diagonal(table[..., 0]), nodes[:, 0] * a, rtol=1e-6, atol=1e-7)
    # the optical depth of a segment does not depend on its direction (its colour does)
    np.testing.assert_allclose(table[..., 3], table[..., 3].T, atol=2e-7)
    assert np.abs(table[..., :3] - table[..., :3].transpose(1, 0, 2)).max() > 0.05


def test_fully_opaque_tf_uses_the_capped_extinction():
    tf = TransferFunction.from_points([0.0, 0.5, 0.5, 1.0], [(1, 0, 0, 0), (1, 0, 0, 0), (0, 0, 1, 1), (0, 0, 1, 1)])
    table = preintegration_table(tf, 0.25, 9)
    # from node 0 (transparent) to node 8 (opaque): the back half is opaque with extinction TAU_CAP
    assert table[0, 8, 3] == pytest.approx(1.0 - math.exp(-TAU_CAP * 0.25 * 0.5), abs=1e-7)
    assert table[0, 8, 3] == 1.0
    # what is seen is the colour just past the step
    np.testing.assert_allclose(table[0, 8, :3], [0, 0, 1], atol=1e-6)
    assert table[0, 3, 3] == 0.0 and table[3, 0, 3] == 0.0


def test_table_bad_input(peaked_tf):
    with pytest.raises(ValueError, match="segment length"):
        preintegration_table(peaked_tf, 0.0, 16)
    with pytest.raises(ValueError, match="preintegration_size"):
        preintegration_table(peaked_tf, 1.0, 1)


def test_square_has_opacity_matches_a_loop():
    rng = np.random.default_rng(1)
    n = 12
    table = np.where(rng.random((n, n)) < 0.04, 0.5, 0.0)
    lo = rng.random(300)
    hi = np.minimum(lo + rng.random(300) * 0.4, 1.0)
    got = square_has_opacity(table, lo, hi)
    for lo_, hi_, g in zip(lo, hi, got):
        a, b = int(math.floor(lo_ * (n - 1))), min(int(math.floor(hi_ * (n - 1))) + 1, n - 1)
        assert g == bool(table[a : b + 1, a : b + 1].any())
    assert 0 < got.sum() < len(got)


def test_bricks_grown_by_the_reach_of_a_slab():
    data = torch.zeros(17, 17, 17)
    data[10, 10, 10] = 1.0  # inside brick 1 along each axis, two voxels past the shared face
    _, hi = brick_ranges(data, 8)
    assert hi[0, 0, 0] == 0.0 and hi[1, 1, 1] == 1.0
    _, hi2 = brick_ranges(data, 8, reach=(2, 2, 2))
    assert torch.all(hi2 == 1.0)  # a slab from brick 0 can reach it
    _, hi3 = brick_ranges(data, 8, reach=(1, 1, 1))
    assert hi3[0, 0, 0] == 0.0


# ---------------------------------------------------------------------- settings
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"preintegration_size": 1}, "preintegration_size"),
        ({"preintegration_size": 2000}, "preintegration_size"),
        ({"preintegration_size": 64.0}, "preintegration_size"),
        ({"jitter_seed": -1}, "jitter_seed"),
        ({"jitter_seed": 1.5}, "jitter_seed"),
        ({"preintegrated": "yes"}, "preintegrated must be true or false"),
        ({"jitter": 1}, "jitter must be true or false"),
    ],
)
def test_settings_reject_bad_values(kw, match):
    with pytest.raises(ValueError, match=match):
        RenderSettings(**kw)


def test_render_accepts_the_new_settings_as_overrides(random_volume, peaked_tf, small_camera):
    a = render(random_volume, peaked_tf, small_camera, views="reference", preintegrated=True, jitter=True)
    s = RenderSettings(preintegrated=True, jitter=True)
    b = render(random_volume, peaked_tf, small_camera, views="reference", settings=s)
    torch.testing.assert_close(a.rgb, b.rgb, atol=0, rtol=0)


# ---------------------------------------------------------------------- exactness
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("value", [0.0, 0.3137, 0.52, 0.6871, 1.0])
@pytest.mark.parametrize("step_vox", [0.37, 1.0, 2.5])
def test_constant_volume_renders_identically_with_and_without_preintegration(backend, value, step_vox, peaked_tf):
    vol = Volume(np.full((17, 9, 9), value, np.float32))
    cam = LightFieldCamera(rows=1, cols=2, width=6, height=5, fov_deg=12.0, eye=(0.02, 0.01, 2.0), near=1.0, far=3.0)
    # (float64 sampling in torch: in float32, interpolating a constant at other positions rounds differently)
    kw = dict(step=step_vox * vol.unit_distance, backend=backend, early_termination=None, background=(0.1, 0.2, 0.3),
              dtype="float64" if backend == "torch" else "float32")  # fmt: skip
    plain = render(vol, peaked_tf, cam, preintegrated=False, **kw)
    pre = render(vol, peaked_tf, cam, preintegrated=True, **kw)
    if value > 0.4:
        assert plain.alpha.min() > 0.05  # the test data is visible
    torch.testing.assert_close(pre.rgb, plain.rgb, atol=1e-7, rtol=0)
    torch.testing.assert_close(pre.alpha, plain.alpha, atol=1e-7, rtol=0)


def _emission_absorption(tf, s_of_t, t0, t1, unit, n=200000):
    """The continuous integral along ``[t0, t1]`` by fine midpoint quadrature in float64 (absorbing exactly)."""
    t = t0 + (np.arange(n) + 0.5) / n * (t1 - t0)
    rgba = tf(s_of_t(t))
    depth = -np.log1p(-np.minimum(rgba[:, 3], 1 - 1e-15)) / unit * (t1 - t0) / n
    w = np.exp(-(np.cumsum(depth) - depth)) * -np.expm1(-depth)
    return (w[:, None] * rgba[:, :3]).sum(0), 1.0 - math.exp(-depth.sum())


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("n_slabs", [65, 33, 17])  # steps of 0.49, 0.97 and 1.88 voxels
@pytest.mark.parametrize("eye_z", [2.0, -2.0])  # the ramp falls / rises along the ray
def test_linear_ramp_matches_the_analytic_integral(backend, n_slabs, eye_z):
    D = 33
    data = np.broadcast_to((np.arange(D) / (D - 1))[:, None, None], (D, 9, 9)).astype(np.float32).copy()
    vol = Volume(data)  # world z = −0.5 … 0.5 holds values 0 … 1 (z extent 1, x/y 0.25)
    tf = ramp_tf()
    cam = axis_camera(eye_z)
    # slabs [(k − ½)·Δs, (k + ½)·Δs] with Δs = 1/n (n odd) tile the box's t ∈ [1.5, 2.5] exactly
    step = 1.0 / n_slabs
    res = render(vol, tf, cam, step=step, backend=backend, early_termination=None, preintegrated=True,
                 dtype="float64" if backend == "torch" else "float32")  # fmt: skip
    plain = render(vol, tf, cam, step=step, backend=backend, early_termination=None, preintegrated=False)

    def s_of_t(t):
        z = np.sign(eye_z) * (abs(eye_z) - t)
        return z + 0.5

    col, alpha = _emission_absorption(tf, s_of_t, 1.5, 2.5, vol.unit_distance)
    assert 0.3 < alpha < 0.999  # the whole ramp contributes
    assert res.alpha.item() == pytest.approx(alpha, abs=1e-3)
    np.testing.assert_allclose(res.rgb[0, :, 0, 0].double().numpy(), col, atol=1e-3)
    # plain sampling at the same step is 6e-3 … 5e-2 off (so the test has teeth)
    assert np.abs(plain.rgb[0, :, 0, 0].double().numpy() - col).max() > 5e-3


def _band_scene():
    """A ball whose value falls linearly through 0.5 at radius 0.3 (0.12 per voxel), and a TF opaque only in
    [0.49, 0.51]: a shell 0.17 voxel thick."""
    n = 40
    z, y, x = np.meshgrid(*[np.linspace(-0.5, 0.5, n)] * 3, indexing="ij")
    r = np.sqrt(x**2 + y**2 + z**2)
    vol = Volume(np.clip(0.5 + (0.3 - r) * 0.12 * (n - 1), 0, 1).astype(np.float32))
    tf = TransferFunction.from_points(
        [0.0, 0.49, 0.49, 0.51, 0.51, 1.0],
        [(1, 1, 1, 0), (1, 1, 1, 0), (1, 1, 1, 1), (1, 1, 1, 1), (1, 1, 1, 0), (1, 1, 1, 0)],
    )
    cam = LightFieldCamera(rows=1, cols=1, width=40, height=40, fov_deg=24.0, eye=(0.01, 0.02, 2.0), near=1.0, far=3.0)
    rays = cam.rays("all", dtype=torch.float64)
    # the ray's closest approach to the centre; rays well inside the shell's silhouette must hit it
    closest = torch.linalg.cross(rays.origins, rays.directions).norm(dim=1).reshape(40, 40)
    inside = closest < 0.3 - 2.0 / (n - 1)
    return vol, tf, cam, inside


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("step_vox", [0.5, 1.0, 2.0])
def test_thin_opaque_band_makes_a_closed_surface(backend, step_vox):
    vol, tf, cam, inside = _band_scene()
    kw = dict(step=step_vox * vol.unit_distance, backend=backend)
    pre = render(vol, tf, cam, preintegrated=True, **kw)
    plain = render(vol, tf, cam, preintegrated=False, **kw)
    assert inside.sum() == 440
    holes_pre = int(((pre.alpha[0, 0] < 0.5) & inside).sum())
    holes_plain = int(((plain.alpha[0, 0] < 0.5) & inside).sum())
    assert holes_pre == 0
    assert holes_plain > 0.3 * 440  # plain sampling steps over the band at a third to most of the pixels
    # opaque everywhere, not just "mostly": at least the early-termination opacity
    assert float(pre.alpha[0, 0][inside].min()) >= 0.99


# ---------------------------------------------------------------------- heuristics inside a slab
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("step_vox", [0.37, 1.3])
def test_heuristics_of_a_homogeneous_slab_are_located_inside_the_slabs(backend, step_vox):
    """Constant slabs of known opacity: every heuristic's depth follows from the definitions exactly."""
    alpha_tf = 0.3
    vol = Volume(np.full((17, 9, 9), 0.5, np.float32))
    tf = TransferFunction.from_points([0.0, 1.0], [(0.2, 0.6, 1.0, alpha_tf)] * 2)
    step = step_vox * vol.unit_distance
    s = RenderSettings(step=step, early_termination=None, preintegrated=True, first_hit_eps=0.2, threshold=0.6,
                       two_layer=(0.3, 0.9))  # fmt: skip
    res = render(vol, tf, axis_camera(2.0), heuristics=HEURISTICS, backend=backend, settings=s,
                 dtype="float64" if backend == "torch" else "float32", return_eye_depth=True)  # fmt: skip
    ks = np.arange(math.ceil(1.5 / step - 1e-12), math.floor(2.5 / step + 1e-12) + 1)
    t = ks * step  # slab centres; on the axis eye depth = distance
    a = 1.0 - (1.0 - alpha_tf) ** (step / vol.unit_distance)
    acc = 1.0 - (1.0 - a) ** np.arange(len(ks) + 1)  # before slab i: acc[i], after: acc[i + 1]
    w = np.diff(acc)

    def crossing(level):
        i = int(np.argmax(acc[1:] >= level))
        assert acc[i + 1] >= level
        return t[i] + ((level - acc[i]) / (acc[i + 1] - acc[i]) - 0.5) * step

    fh_alpha = 1.0 - (1.0 - 0.2) ** (step / vol.unit_distance)
    expected = {
        "first_hit": t[0] + (fh_alpha / a - 0.5) * step,
        "threshold": crossing(0.6),
        "two_layer": crossing(0.9) if acc[-1] >= 0.9 else crossing(0.3),
        "peak": t[0],  # every slab is equally opaque: the first one
        "gradient": t[0],  # weights fall along the ray
        "expected": float((w * t).sum() / w.sum()),
    }
    tol = 2e-6 if backend == "numba" else 3e-7  # eye depths come back as float32
    for h in HEURISTICS:
        assert res.eye_depth[h].item() == pytest.approx(expected[h], abs=tol), h


# ---------------------------------------------------------------------- references and backends
def test_preintegrated_marcher_equals_slow_loop_reference(random_volume, peaked_tf, small_camera):
    cam = small_camera.with_(convergence=2.0)
    step = 0.7 * random_volume.unit_distance
    view = 2
    # no early termination: a table lookup a little off would move the stop by a whole slab
    kw = dict(views=[view], step=step, early_termination=None, heuristics=("two_layer",), return_eye_depth=True,
              preintegrated=True, jitter=True, jitter_seed=5)  # fmt: skip
    rgb, alpha, depth = reference_render(random_volume, peaked_tf, cam, view, step, preintegrated=True,
                                         offsets=jitter_offsets(5, [view], 80))  # fmt: skip
    assert alpha.max() > 0.3 and alpha.min() < 0.9
    errs = []
    # bilinear lookups in the table: the error falls roughly as (1/N)² (measured: α 1.2e-3 → 6e-5, RGB 1.5e-3
    # → 1.3e-4, depth 1.9e-3 → 1.6e-4 world units from N = 128 to 512)
    for size, tol_alpha, tol_depth in ((128, 1.5e-3, 2.5e-3), (512, 1e-4, 2.5e-4)):
        res = render(random_volume, peaked_tf, cam, preintegration_size=size, **kw)
        errs.append(np.abs(res.rgb[0].permute(1, 2, 0).numpy() - rgb).max())
        np.testing.assert_allclose(res.alpha[0, 0].numpy(), alpha, atol=tol_alpha)
        expect = np.where(np.isinf(depth), cam.far, depth)
        np.testing.assert_allclose(res.eye_depth["two_layer"][0, 0].numpy(), expect, atol=tol_depth)
    assert errs[1] < 2e-4 and errs[1] < errs[0] / 6


@pytest.mark.parametrize(
    "kw",
    [
        dict(preintegrated=True),
        dict(preintegrated=False, jitter=True, jitter_seed=3),
        dict(preintegrated=True, jitter=True, shading=Shading()),
        dict(preintegrated=True, shading=Shading(light=(0.3, 1.0, 0.5)), early_termination=0.9),
    ],
)
def test_numba_kernel_equals_torch_path(random_volume, peaked_tf, small_camera, kw):
    kw = dict(heuristics=HEURISTICS, step=0.45 * random_volume.unit_distance, **kw)
    a = render(random_volume, peaked_tf, small_camera, backend="numba", **kw)
    b = render(random_volume, peaked_tf, small_camera, backend="torch", dtype="float64", **kw)
    c = render(random_volume, peaked_tf, small_camera, backend="torch", dtype="float32", **kw)
    torch.testing.assert_close(a.rgb, b.rgb, atol=1e-6, rtol=0)
    torch.testing.assert_close(a.alpha, b.alpha, atol=1e-6, rtol=0)
    torch.testing.assert_close(a.rgb, c.rgb, atol=5e-5, rtol=0)
    for h in HEURISTICS:
        torch.testing.assert_close(a.depth[h], b.depth[h], atol=1e-6, rtol=0, msg=h)


# ---------------------------------------------------------------------- empty-space skipping
@pytest.mark.parametrize("backend", BACKENDS)
def test_skipping_keeps_slabs_that_straddle_a_brick_face(backend):
    """A sharp step right on a brick face and a TF opaque only between the two sides: the slab that crosses
    the face starts in a brick whose own voxels are all 0 (transparent under the TF)."""
    data = np.zeros((33, 12, 12), np.float32)
    data[17:] = 1.0  # voxels 0…16 are 0: brick 3 (voxels 12…16) is all 0, brick 4 holds the step
    vol = Volume(data)
    tf = TransferFunction.from_points([0.0, 0.4, 0.4, 0.6, 0.6, 1.0],
                                      [(1, 0, 0, 0), (1, 0, 0, 0), (1, 0, 0, 1), (0, 0, 1, 1), (0, 0, 1, 0),
                                       (0, 0, 1, 0)])  # fmt: skip
    for eye_z in (-2.0, 2.0):  # entering from the 0 side and from the 1 side
        cam = LightFieldCamera(rows=1, cols=1, width=7, height=7, fov_deg=6.0, eye=(0.0, 0.0, eye_z), near=1.0,
                               far=3.0)  # fmt: skip
        kw = dict(step=2.0 * vol.unit_distance, backend=backend, preintegrated=True, heuristics=HEURISTICS,
                  brick_size=4)  # fmt: skip
        on = render(vol, tf, cam, empty_space_skipping=True, **kw)
        off = render(vol, tf, cam, empty_space_skipping=False, **kw)
        assert float(off.alpha.min()) > 0.5  # every ray meets the band
        torch.testing.assert_close(on.rgb, off.rgb, atol=1e-6, rtol=0)
        torch.testing.assert_close(on.alpha, off.alpha, atol=1e-6, rtol=0)
        for h in HEURISTICS:
            torch.testing.assert_close(on.depth[h], off.depth[h], atol=1e-6, rtol=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_space_skipping_leaves_preintegrated_image_unchanged(backend, peaked_tf):
    vol = blob_volume()
    cam = LightFieldCamera(rows=2, cols=2, width=16, height=16, baseline=0.05, eye=(0.2, 0.1, 2.0), near=1.0, far=3.0)
    kw = dict(heuristics=HEURISTICS, early_termination=None, backend=backend, preintegrated=True, jitter=True)
    on = render(vol, peaked_tf, cam, empty_space_skipping=True, brick_size=4, **kw)
    off = render(vol, peaked_tf, cam, empty_space_skipping=False, **kw)
    torch.testing.assert_close(on.rgb, off.rgb, atol=1e-6, rtol=0)
    for h in HEURISTICS:
        torch.testing.assert_close(on.depth[h], off.depth[h], atol=1e-6, rtol=0)
    if backend == "numba":
        assert on.samples < 0.6 * off.samples


# ---------------------------------------------------------------------- jitter
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("preintegrated", [False, True])
def test_jittered_homogeneous_slab_has_the_opacity_of_its_own_lattice(backend, preintegrated):
    alpha_tf = 0.2
    vol = Volume(np.full((17, 9, 9), 0.5, np.float32))  # z-extent 1, x/y 0.5
    tf = TransferFunction.from_points([0.0, 1.0], [(0.2, 0.6, 1.0, alpha_tf)] * 2)
    cam = axis_camera(2.0, size=5, fov_deg=4.0)
    step = 0.77 * vol.unit_distance  # 20.8 steps across the slab: 20 or 21 samples, by the offset
    res = render(vol, tf, cam, step=step, backend=backend, early_termination=None, jitter=True, jitter_seed=11,
                 preintegrated=preintegrated,
                 dtype="float64" if backend == "torch" else "float32")  # fmt: skip
    j = jitter_offsets(11, [0], 25)
    zpt = cam.rays("all", dtype=torch.float64).z_per_t.numpy()
    t0, t1 = 1.5 / zpt, 2.5 / zpt  # the box's z faces along each ray
    n = np.floor(t1 / step - j) - np.ceil(t0 / step - j) + 1
    expected = 1.0 - (1.0 - alpha_tf) ** (n * step / vol.unit_distance)
    assert len(set(n.tolist())) == 2  # the offsets really change the number of samples
    np.testing.assert_allclose(res.alpha.reshape(-1).double().numpy(), expected, atol=2e-6)


def test_jitter_is_seeded_per_view_and_off_by_default(random_volume, peaked_tf, small_camera):
    kw = dict(backend="numba", jitter=True, jitter_seed=7)
    whole = render(random_volume, peaked_tf, small_camera, **kw)
    again = render(random_volume, peaked_tf, small_camera, **kw)
    one = render(random_volume, peaked_tf, small_camera, views=[5], **kw)
    other = render(random_volume, peaked_tf, small_camera, backend="numba", jitter=True, jitter_seed=8)
    unjittered = render(random_volume, peaked_tf, small_camera, backend="numba")
    default = render(random_volume, peaked_tf, small_camera, backend="numba", jitter=False, jitter_seed=99)
    torch.testing.assert_close(whole.rgb, again.rgb, atol=0, rtol=0)
    torch.testing.assert_close(whole.rgb[5:6], one.rgb, atol=0, rtol=0)  # a view's offsets are its own
    assert (whole.rgb - other.rgb).abs().max() > 1e-3
    assert (whole.rgb - unjittered.rgb).abs().max() > 1e-3
    torch.testing.assert_close(default.rgb, unjittered.rgb, atol=0, rtol=0)  # the seed means nothing without jitter
    assert RenderSettings().jitter is False
    assert RenderSettings().preintegrated is True  # the default since the benchmark in docs/benchmarks.md
    offs = jitter_offsets(7, list(range(9)), 80)
    assert offs.min() >= 0.0 and offs.max() < 1.0 and abs(offs.mean() - 0.5) < 0.05


# ---------------------------------------------------------------------- extremes
@pytest.mark.parametrize("backend", BACKENDS)
def test_preintegrated_extremes_stay_exact_or_finite(backend, random_volume, peaked_tf):
    cam = axis_camera(2.0, size=3, fov_deg=5.0)
    opaque = TransferFunction.from_points([0, 1], [(0.5, 0.5, 0.5, 1), (0.5, 0.5, 0.5, 1)])
    res = render(random_volume, opaque, cam, heuristics=HEURISTICS, backend=backend, preintegrated=True)
    assert torch.all(res.alpha == 1.0)
    torch.testing.assert_close(res.rgb, torch.full_like(res.rgb, 0.5))
    empty = TransferFunction.from_points([0, 1], [(1, 1, 1, 0), (1, 1, 1, 0)])
    res = render(random_volume, empty, cam, heuristics=HEURISTICS, backend=backend, preintegrated=True)
    assert torch.all(res.alpha == 0) and torch.all(res.rgb == 0)
    assert all(torch.all(d == 1.0) for d in res.depth.values())
    for step_vox, size in ((1e-3, 2), (4.0, 2), (0.5, 1024)):
        res = render(random_volume, peaked_tf, cam, heuristics=HEURISTICS, backend=backend, preintegrated=True,
                     step=step_vox * random_volume.unit_distance, preintegration_size=size)  # fmt: skip
        assert torch.isfinite(res.rgb).all() and torch.isfinite(res.alpha).all()
        assert all(torch.isfinite(d).all() and d.min() >= 0 and d.max() <= 1 for d in res.depth.values())


def test_preintegration_table_is_built_once_per_tf_and_step(random_volume, peaked_tf, small_camera):
    preintegration_table.cache_clear()
    for _ in range(3):
        render(random_volume, peaked_tf, small_camera, views="reference", preintegrated=True)
    other = smooth_random_volume(seed=4)  # same unit distance: the same table
    render(other, peaked_tf, small_camera, views="reference", preintegrated=True)
    info = preintegration_table.cache_info()
    assert info.misses == 1
