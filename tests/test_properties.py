"""Property-based tests (Hypothesis) over the input space's extremes: cameras, render settings, transfer functions
and tiny volumes (1–8 voxels a side; constant, spiky, with NaN), on both marcher backends.

What every example must satisfy: the call gives one clear error (a ``ValueError`` in one line) or finite outputs in
range; the reference view of a synthesis is the ray cast; the ray-subset marcher equals the full render;
``recast=1.0`` equals the full light field; the depth layers composite to the reference. Failures these found are
pinned as regular tests at the end of the file.

Profiles: the default runs a few examples per property (the whole file well under 60 s); the ``slow`` tests
(``pytest -m slow``) run the same properties under the ``lfnet-slow`` profile with many more examples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lfnet.camera import LightFieldCamera
from lfnet.jsonio import dumps
from lfnet.metrics import IDENTICAL, NO_VIEWS, lightfield_scores
from lfnet.render import RenderSettings, render, render_rays
from lfnet.render.layers import composite_layers
from lfnet.stability.cost import ResourceLimitError
from lfnet.stability.scene_checks import missed_views, scene_warnings
from lfnet.synthesis.pipeline import synthesise
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume, replace_nonfinite

COMMON = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large], derandomize=True)
settings.register_profile("lfnet-default", max_examples=30, **COMMON)
settings.register_profile("lfnet-slow", max_examples=400, **COMMON)
DEFAULT, SLOW = settings.get_profile("lfnet-default"), settings.get_profile("lfnet-slow")
BACKENDS = ("numba", "torch")


# ------------------------------------------------------------------------------------------------ strategies
@st.composite
def volumes(draw):
    """Raw ``D×H×W`` arrays of 1–8 voxels a side: random, constant, spiky (one voxel lit) or random with NaN/Inf."""
    shape = tuple(draw(st.integers(1, 8)) for _ in range(3))
    kind = draw(st.sampled_from(["random", "constant", "spiky", "nan"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    if kind == "constant":
        data = np.full(shape, draw(st.floats(0, 1)), np.float32)
    elif kind == "spiky":
        data = np.zeros(shape, np.float32)
        data[tuple(int(rng.integers(n)) for n in shape)] = 1.0
    else:
        data = rng.random(shape).astype(np.float32)
        if kind == "nan":
            bad = rng.random(shape) < draw(st.floats(0.01, 1.0))
            data[bad] = rng.choice([np.nan, np.inf, -np.inf], size=int(bad.sum()))
    spacing = tuple(draw(st.floats(0.2, 5.0)) for _ in range(3))
    return data, spacing


def build_volume(raw) -> Volume:
    """A :class:`Volume` as :func:`lfnet.volume.load_volume` makes one: NaN/Inf replaced and counted."""
    data, spacing = raw
    clean, bad = replace_nonfinite(data)
    vol = Volume(clean, spacing=spacing)  # fewer than 2 voxels on an axis: a clear ValueError
    vol.meta["nonfinite_voxels"] = bad
    return vol


@st.composite
def transfer_functions(draw):
    """Random control points, including all-transparent and all-opaque ones."""
    kind = draw(st.sampled_from(["random", "transparent", "opaque"]))
    n = draw(st.integers(2, 5))
    inner = sorted(draw(st.lists(st.floats(0.01, 0.99), min_size=n - 2, max_size=n - 2, unique=True)))
    pos = [0.0, *inner, 1.0]
    colour = st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1))
    rgba = []
    for _ in pos:
        r, g, b = draw(colour)
        a = {"transparent": 0.0, "opaque": 1.0}.get(kind, None)
        rgba.append((r, g, b, draw(st.floats(0, 1)) if a is None else a))
    return TransferFunction.from_points(pos, rgba)


@st.composite
def cameras(draw):
    """Distance, baseline, FOV, grid, resolution and convergence over many orders of magnitude."""
    distance = draw(st.sampled_from([0.05, 0.3, 1.9, 7.0, 1e3, 1e6]))
    direction = draw(st.sampled_from([(0.0, 0.0, 1.0), (1.0, 0.2, 0.1), (0.0, -1.0, 0.0)]))
    kw = dict(
        rows=draw(st.integers(1, 4)),
        cols=draw(st.integers(1, 4)),
        baseline=draw(st.sampled_from([0.0, 1e-6, 0.006, 0.05, 1.0, 1e6])),
        fov_deg=draw(st.sampled_from([0.01, 0.5, 10.0, 30.0, 90.0, 179.0, 179.99])),
        width=draw(st.integers(1, 9)),
        height=draw(st.integers(1, 9)),
        convergence=draw(st.sampled_from([None, None, 0.5, 2.0, 1e4])),
    )
    return LightFieldCamera.looking_at_volume(distance=distance, direction=direction, **kw)


@st.composite
def render_settings(draw):
    """Step (in voxels, from far below the warning to far above it), early termination, pre-integration, jitter."""
    return dict(
        step_voxels=draw(st.sampled_from([1e-3, 1 / 64, 0.25, 0.5, 1.0, 4.0, 20.0])),
        early_termination=draw(st.sampled_from([None, 0.5, 0.99, 1.0])),
        preintegrated=draw(st.booleans()),
        jitter=draw(st.booleans()),
        empty_space_skipping=draw(st.booleans()),
        preintegration_size=16,  # a small table: fast to build, the same code path
        lut_size=256,
    )


def make_settings(s: dict, vol: Volume) -> RenderSettings:
    s = dict(s)
    return RenderSettings(step=s.pop("step_voxels") * vol.unit_distance, **s)


# ------------------------------------------------------------------------------------------------ checks
def one_clear_error(exc: BaseException) -> None:
    """The only errors allowed: a ``ValueError`` (a ``ResourceLimitError`` is one) with a one-line message."""
    assert isinstance(exc, ValueError), f"{type(exc).__name__}: {exc}"
    assert str(exc) and "\n" not in str(exc), repr(exc)


def assert_finite_in_range(name: str, t: torch.Tensor) -> None:
    assert bool(torch.isfinite(t).all()), f"{name} has non-finite values"
    assert float(t.min()) >= 0.0 and float(t.max()) <= 1.0 + 1e-6, f"{name} outside [0, 1]: {t.min()}…{t.max()}"


def scene_or_error(raw, tf, cam, s):
    try:
        vol = build_volume(raw)
        st_ = make_settings(s, vol)
    except ValueError as exc:
        one_clear_error(exc)
        return None
    return vol, st_


def scene_and_cast(raw, tf, cam, s, views, backend):
    """``(volume, settings, cast)`` of a valid scene, or ``None`` for a scene refused with one clear error or a cast
    over the sample budget (a refusal the other checks already cover)."""
    scene = scene_or_error(raw, tf, cam, s)
    if scene is None:
        return None
    vol, rs = scene
    try:
        return vol, rs, render(vol, tf, cam, views=views, heuristics=(), settings=rs, backend=backend)
    except ResourceLimitError:
        return None


def check_render_is_finite_or_one_error(raw, tf, cam, s, backend):
    scene = scene_or_error(raw, tf, cam, s)
    if scene is None:
        return
    vol, rs = scene
    scene_warnings(vol, cam, rs)  # the checks themselves never fail on a valid scene
    try:
        res = render(vol, tf, cam, views="all", heuristics=("two_layer", "first_hit"), settings=rs, backend=backend)
    except ValueError as exc:
        one_clear_error(exc)
        assert isinstance(exc, ResourceLimitError) or "must" in str(exc), str(exc)
        return
    assert_finite_in_range("rgb", res.rgb)
    assert_finite_in_range("alpha", res.alpha)
    for h, zb in res.depth.items():
        assert_finite_in_range(f"depth[{h}]", zb)


def check_subset_equals_full(raw, tf, cam, s, backend, seed):
    scene = scene_and_cast(raw, tf, cam, s, "all", backend)
    if scene is None:
        return
    vol, rs, full = scene
    n = cam.n_views * cam.height * cam.width
    g = torch.Generator().manual_seed(seed)
    flat = torch.randperm(n, generator=g)[: max(1, n // 3)]
    sub = render_rays(vol, tf, cam, flat, settings=rs, backend=backend)
    expect = full.rgb.reshape(cam.n_views, 3, -1).permute(0, 2, 1).reshape(-1, 3)[flat]
    torch.testing.assert_close(sub.rgb, expect, atol=2e-6, rtol=0)
    torch.testing.assert_close(sub.alpha, full.alpha.reshape(-1)[flat], atol=2e-6, rtol=0)


def check_synthesis(raw, tf, cam, s, backend, layers):
    """Reference view = the ray cast; recast=1.0 = the full light field; the layers composite to the reference;
    the scores serialise as strict JSON."""
    scene = scene_and_cast(raw, tf, cam, s, "reference", backend)
    if scene is None:
        return
    vol, rs, ref = scene
    try:
        res = synthesise(vol, tf, cam, settings=rs, render_backend=backend, layers=layers, split_timing=False)
    except ValueError as exc:  # e.g. layered warping on 1-pixel views
        one_clear_error(exc)
        return
    assert_finite_in_range("lightfield", res.lightfield)
    assert bool(torch.isfinite(res.disparity).all())
    torch.testing.assert_close(res.reference, ref.rgb[0], atol=2e-6, rtol=0)
    torch.testing.assert_close(res.lightfield[cam.reference_view], ref.rgb[0], atol=2e-5, rtol=0)
    if layers > 1:
        lay = res.layers
        torch.testing.assert_close(composite_layers(lay.colour[0], lay.alpha[0]), ref.rgb[0], atol=2e-5, rtol=0)
    full = render(vol, tf, cam, views="all", heuristics=(), settings=rs, backend=backend).rgb
    exact = synthesise(vol, tf, cam, settings=rs, render_backend=backend, recast=1.0, split_timing=False)
    torch.testing.assert_close(exact.lightfield, full, atol=2e-6, rtol=0)
    scores = lightfield_scores(res.lightfield, full, cam.reference_view)  # views below 11 px: SSIM null
    dumps(scores)  # raises on NaN/Infinity
    for entry in scores.values():
        assert entry["mean"] is not None or entry["reason"] in (IDENTICAL, NO_VIEWS) or "SSIM's" in entry["reason"]


# ------------------------------------------------------------------------------------------------ properties
def _property(check, *strategies):
    """The default-profile test and its slow twin for one check."""

    @DEFAULT
    @given(st.tuples(*strategies))
    def default(args):
        check(*args)

    @pytest.mark.slow
    @SLOW
    @given(st.tuples(*strategies))
    def slow(args):
        check(*args)

    return default, slow


backends = st.sampled_from(BACKENDS)
test_render_is_finite_or_one_error, test_render_is_finite_or_one_error_slow = _property(
    check_render_is_finite_or_one_error, volumes(), transfer_functions(), cameras(), render_settings(), backends
)
test_ray_subset_equals_full_render, test_ray_subset_equals_full_render_slow = _property(
    check_subset_equals_full, volumes(), transfer_functions(), cameras(), render_settings(), backends,
    st.integers(0, 1000),
)  # fmt: skip
test_synthesis_properties, test_synthesis_properties_slow = _property(
    check_synthesis, volumes(), transfer_functions(), cameras(), render_settings(), backends, st.sampled_from([1, 3])
)


def test_scene_warnings_name_each_condition_once():
    """The warnings' own geometry on exact cases (the properties above only check they never fail)."""
    vol = Volume(np.linspace(0, 1, 64, dtype=np.float32).reshape(4, 4, 4))
    sound = LightFieldCamera.looking_at_volume(distance=1.9, rows=3, cols=3, width=16, height=16)
    assert scene_warnings(vol, sound, RenderSettings()) == []
    wide = sound.with_(baseline=1e6)
    w = scene_warnings(vol, wide, RenderSettings())
    assert any(m.startswith("8 of 9 views miss the volume entirely") for m in w)
    assert any("largest disparity" in m for m in w) and len(set(w)) == len(w)
    inside = LightFieldCamera.looking_at_volume(distance=0.1, rows=1, cols=1, width=8, height=8)
    assert any("reference eye inside the volume's box" in m for m in scene_warnings(vol, inside))
    cut = sound.with_(near=1.6)  # the box's front face is at eye depth 1.9 − 0.5 = 1.4
    assert any("nearer than the near plane" in m for m in scene_warnings(vol, cut))
    assert any("below 1/64 voxel" in m for m in scene_warnings(vol, sound, RenderSettings(step=1e-4)))
    assert any("above 4 voxels" in m for m in scene_warnings(vol, sound, RenderSettings(step=2.0)))
    assert any("within 1° of 180°" in m for m in scene_warnings(vol, sound.with_(fov_deg=179.5)))
    assert any("within 1° of 0°" in m for m in scene_warnings(vol, sound.with_(fov_deg=0.5)))
    flat = Volume(np.full((3, 3, 3), 0.25, np.float32))
    assert any("constant" in m for m in scene_warnings(flat, sound))
    clean, bad = replace_nonfinite(np.full((3, 3, 3), np.nan, np.float32))
    dead = Volume(clean)
    dead.meta["nonfinite_voxels"] = bad
    assert scene_warnings(dead, sound)[0].startswith("the volume is all NaN or Inf (27 voxels")


def test_a_view_beside_the_volume_is_reported_as_missing_it():
    """Exactly the views the frustum test must find: a 3×1 grid whose outer views sit 5 units aside, looking along
    −z with a 10° field of view, cannot see the unit box; the centre one does."""
    vol = Volume(np.ones((2, 2, 2), np.float32) * 0.5)
    cam = LightFieldCamera.looking_at_volume(
        distance=3.0, rows=1, cols=3, baseline=5.0, fov_deg=10.0, width=8, height=8
    )

    assert missed_views(vol, cam) == [0, 2]
    res = render(vol, TransferFunction.from_points([0, 1], [(1, 1, 1, 1), (1, 1, 1, 1)]), cam, views="all")
    assert float(res.alpha[0].max()) == 0.0 and float(res.alpha[2].max()) == 0.0 and float(res.alpha[1].max()) > 0


def test_the_sample_budget_refuses_before_marching():
    vol = Volume(np.random.default_rng(0).random((4, 4, 4), dtype=np.float32))
    cam = LightFieldCamera.looking_at_volume(distance=1.9, rows=1, cols=1, width=4, height=4)
    tf = TransferFunction.from_points([0, 1], [(1, 1, 1, 0.5), (1, 1, 1, 0.5)])
    with pytest.raises(ResourceLimitError, match=r"render\.max_samples_per_ray=100"):
        render(vol, tf, cam, step=0.01, max_samples_per_ray=100)  # the box's diagonal is 1.73: 174 samples
    assert math.isfinite(float(render(vol, tf, cam, step=0.01, max_samples_per_ray=200).rgb.sum()))
