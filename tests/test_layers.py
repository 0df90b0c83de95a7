"""Depth layers of the reference cast (lfnet.render.layers) and layered warping (lfnet.synthesis.layered_warp)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.render import LayerSettings, RenderSettings, Shading, render
from lfnet.render.layers import composite_layers, inverse_depth_tolerance
from lfnet.synthesis.layered_warp import layer_disparities, warp_layers
from lfnet.synthesis.pipeline import synthesise
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

from .conftest import smooth_random_volume

D = 48  # slab volume edge: array axis 0 is world z, towards the eye at +z


def slab_scene(features: bool = True, front_alpha: float = 0.3) -> tuple[Volume, TransferFunction]:
    """Two thin semi-transparent slabs facing the camera, the front one at array z ≈ 32 (values around 0.5, red),
    the back one at z ≈ 10 (values around 0.9, green); each carries one brighter square at its own place."""
    a = np.zeros((D, D, D), np.float32)
    a[31:34] = 0.45
    a[9:12] = 0.85
    if features:
        a[31:34, 14:20, 26:32] = 0.55  # front: a redder square right of centre
        a[9:12, 28:34, 14:20] = 0.95  # back: a greener square left of centre, lower rows
    tf = TransferFunction.from_points(
        [0.0, 0.4, 0.45, 0.55, 0.6, 0.8, 0.85, 0.95, 1.0],
        [
            (0, 0, 0, 0),
            (0, 0, 0, 0),
            (0.3, 0, 0, front_alpha),
            (1, 0, 0, front_alpha),
            (0, 0, 0, 0),
            (0, 0, 0, 0),
            (0, 0.3, 0, 0.5),
            (0, 1, 0, 0.5),
            (0, 0, 0, 0),
        ],
    )
    return Volume(a, name="slabs"), tf


def slab_camera(size: int = 64, baseline: float = 0.03) -> LightFieldCamera:
    return LightFieldCamera(rows=3, cols=3, baseline=baseline, width=size, height=size)


def opaque_tf() -> TransferFunction:
    return TransferFunction.from_points(
        [0.0, 0.5, 0.55, 1.0], [(0, 0, 0, 0), (0, 0, 0, 0), (1, 0.8, 0.6, 1), (1, 1, 1, 1)]
    )


@pytest.mark.parametrize("backend", ["numba", "torch"])
@pytest.mark.parametrize("preintegrated", [True, False])
@pytest.mark.parametrize("K", [2, 8])
def test_layers_composite_to_the_reference_render(backend, preintegrated, K, peaked_tf, small_camera):
    """Compositing a ray's layers front to back gives the ray's colour (≤ 1e-5), shaded or not."""
    vol = smooth_random_volume()
    for shading in (None, Shading()):
        st = RenderSettings(preintegrated=preintegrated, shading=shading)
        res = render(vol, peaked_tf, small_camera, views="reference", settings=st, backend=backend,
                     layers=LayerSettings(max_layers=K, tolerance_px=0.05))  # fmt: skip
        lay = res.layers
        assert lay.colour.shape == (1, K, 3, 8, 10) and lay.count.max() <= K
        assert lay.count.max() >= 2  # the random volume is semi-transparent: rays keep several layers
        torch.testing.assert_close(composite_layers(lay.colour[0], lay.alpha[0]), res.rgb[0], atol=1e-5, rtol=0)
        # unused slots are empty, used ones ordered front to back
        used = torch.arange(K).reshape(1, K, 1, 1, 1) < lay.count[:, None]
        assert torch.all(lay.alpha[~used] == 0) and torch.all(torch.isinf(lay.depth[~used]))
        d = torch.where(used, lay.depth, torch.full_like(lay.depth, float("inf")))
        assert torch.all(d[:, 1:] >= d[:, :-1])


def test_numba_and_torch_layers_agree(peaked_tf, small_camera):
    vol = smooth_random_volume()
    split = LayerSettings(max_layers=3, tolerance_px=0.05)
    lay = {b: render(vol, peaked_tf, small_camera, views="reference", backend=b, layers=split).layers
           for b in ("numba", "torch")}  # fmt: skip
    a, b = lay["numba"], lay["torch"]
    same = a.count == b.count
    assert same.float().mean() > 0.95  # float32 vs float64 state may flip a boundary sample on a ray or two
    m = same[:, None].expand_as(a.alpha)
    torch.testing.assert_close(a.alpha[m], b.alpha[m], atol=2e-5, rtol=0)
    fin = m & torch.isfinite(a.depth)
    torch.testing.assert_close(a.depth[fin], b.depth[fin], atol=1e-4, rtol=1e-5)


def test_an_opaque_scene_keeps_one_layer_per_pixel(blob, small_camera):
    for backend in ("numba", "torch"):
        lay = render(blob, opaque_tf(), small_camera, views="reference", backend=backend,
                     layers=LayerSettings(max_layers=8)).layers  # fmt: skip
        assert lay.count.max() == 1 and lay.count.sum() > 10


def test_layer_depths_and_spans_follow_the_slabs():
    vol, tf = slab_scene(features=False)
    cam = slab_camera()
    res = render(
        vol, tf, cam, views="reference", layers=LayerSettings(max_layers=4, tolerance_px=0.1), preintegrated=False
    )
    lay = res.layers
    centre = (slice(None), slice(None), 0, 32, 32)
    assert lay.count[0, 0, 32, 32] == 2
    # array z = 32 and 10 → world z = k/(D−1) − 0.5; the eye is at z = 2.2 looking down −z
    z_front, z_back = 2.2 - (32 / (D - 1) - 0.5), 2.2 - (10 / (D - 1) - 0.5)
    np.testing.assert_allclose(lay.depth[centre][0, :2].numpy(), [z_front, z_back], atol=0.02)
    assert torch.all(lay.near[centre][0, :2] <= lay.depth[centre][0, :2])
    assert torch.all(lay.far[centre][0, :2] >= lay.depth[centre][0, :2])


def _centroid_x_y(img: torch.Tensor) -> tuple[float, float]:
    w = img.clamp_min(0)
    ys, xs = torch.meshgrid(torch.arange(img.shape[0]).float(), torch.arange(img.shape[1]).float(), indexing="ij")
    return float((w * xs).sum() / w.sum()), float((w * ys).sum() / w.sum())


def test_two_slabs_warp_each_by_its_own_disparity():
    """Each slab's bright square lands where its own analytic disparity puts it; one depth misplaces one of them."""
    vol, tf = slab_scene()
    cam = slab_camera(baseline=0.06)
    st = RenderSettings(preintegrated=False)
    fine = LayerSettings(tolerance_px=0.2)  # the slabs lie 0.9 px of disparity apart in the corner views
    # disparity per grid step of a plane at eye depth z (no convergence): B·W / (2·tan(θ/2)) / z
    z = {"front": 2.2 - (32 / (D - 1) - 0.5), "back": 2.2 - (10 / (D - 1) - 0.5)}
    disp = {k: cam.baseline * cam.width / (2 * cam.tan_half_fov_x) / v for k, v in z.items()}
    layered = synthesise(vol, tf, cam, settings=st, layers=2, layering=fine).lightfield
    single = synthesise(vol, tf, cam, settings=st).lightfield
    ref, right = cam.reference_view, 5  # view (1, 2): one grid step right of the reference
    flat = {"front": 0.3 * 0.3, "back": 0.3 * 0.5}  # a slab's flat level in its channel, to subtract

    def feature_x(lf, v, ch, level):
        return _centroid_x_y((lf[v, ch] - level).clamp_min(0) * (lf[v, ch] > level + 0.05))[0]

    errors = {}
    for name, ch in (("front", 0), ("back", 1)):
        x0 = feature_x(layered, ref, ch, flat[name])
        shift = feature_x(layered, right, ch, flat[name]) - x0
        errors[name] = abs(shift + disp[name])  # content moves by −d·Δ in a view right of the reference
        assert errors[name] < 0.15, (name, shift, -disp[name])
    # the single-depth warp moves both by one disparity: the slabs' disparities differ by > 0.6 px here
    assert abs(disp["front"] - disp["back"]) > 0.6
    worst = max(abs(feature_x(single, right, ch, flat[n]) - feature_x(single, ref, ch, flat[n]) + disp[n])
                for n, ch in (("front", 0), ("back", 1)))  # fmt: skip
    assert worst > 0.4


def test_layered_synthesis_beats_single_depth_on_two_slabs():
    vol, tf = slab_scene()
    cam = LightFieldCamera(rows=5, cols=5, baseline=0.03, width=48, height=48)
    st = RenderSettings()  # pre-integrated: point sampling's lattice makes the thin slabs flicker between views
    truth = render(vol, tf, cam, views="all", heuristics=(), settings=st).rgb
    keep = torch.ones(cam.n_views, dtype=torch.bool)
    keep[cam.reference_view] = False

    def mse(lf):
        return float(((lf - truth)[keep] ** 2).mean())

    single = mse(synthesise(vol, tf, cam, settings=st).lightfield)
    fine = LayerSettings(tolerance_px=0.2)
    splat = mse(synthesise(vol, tf, cam, settings=st, layers=2, layering=fine).lightfield)
    backward = mse(synthesise(vol, tf, cam, settings=st, layers=2, layering=replace(fine, warp="backward")).lightfield)
    assert splat < 0.6 * single and splat < backward  # measured: 0.46× and 0.55×


def test_layers_1_is_single_depth_synthesis_bit_for_bit(peaked_tf, small_camera):
    vol = smooth_random_volume()
    a = synthesise(vol, peaked_tf, small_camera)
    b = synthesise(vol, peaked_tf, small_camera, layers=1, layering=LayerSettings(max_layers=6, tolerance_px=0.1))
    assert torch.equal(a.lightfield, b.lightfield) and b.layers is None and b.timings["layers"] == 0.0


@pytest.mark.parametrize("method", ["splat", "backward"])
def test_layered_synthesis_keeps_the_reference_view_and_reports_its_stages(method, peaked_tf, small_camera):
    vol = smooth_random_volume()
    res = synthesise(vol, peaked_tf, small_camera, layers=4, layering=LayerSettings(warp=method),
                     refine_steps=1)  # fmt: skip
    torch.testing.assert_close(res.lightfield[small_camera.reference_view], res.reference, atol=1e-5, rtol=0)
    assert res.layers is not None and res.layer_disparity.shape == (4, 1, 8, 10)
    assert {"layers", "warp"} <= set(res.timings) and res.lightfield.min() >= 0 and res.lightfield.max() <= 1


def test_backward_layer_warp_kornia_equals_the_kernel(peaked_tf, small_camera):
    vol = smooth_random_volume()
    res = synthesise(vol, peaked_tf, small_camera, layers=3, layering=LayerSettings(tolerance_px=0.05))
    for steps in (0, 2):
        args = (res.layers, res.layer_disparity, small_camera.grid, small_camera.reference_index, steps, (0.1, 0.2, 0))
        a = warp_layers(*args, method="backward", backend="numba")
        b = warp_layers(*args, method="backward", backend="kornia")
        torch.testing.assert_close(a, b, atol=2e-5, rtol=0)


def test_layered_synthesis_works_with_recasting_and_on_the_torch_marcher(peaked_tf, small_camera):
    vol = smooth_random_volume()
    res = synthesise(vol, peaked_tf, small_camera, layers=2, recast=0.1, render_backend="torch")
    assert res.recast_pixels.numel() == round(0.1 * 8 * 8 * 10)
    truth = render(vol, peaked_tf, small_camera, views="all", heuristics=(), backend="torch").rgb

    def pixels(lf):  # [V, 3, H, W] -> [V·H·W, 3] in the flat pixel order of recast_pixels
        return lf.permute(0, 2, 3, 1).reshape(-1, 3)[res.recast_pixels]

    torch.testing.assert_close(pixels(res.lightfield), pixels(truth), atol=1e-5, rtol=0)


def test_the_transmittance_floor_keeps_what_an_opaque_front_hides():
    vol, _ = slab_scene(features=False)
    tf = TransferFunction.from_points(
        [0.0, 0.4, 0.45, 0.55, 0.8, 0.85, 0.95, 1.0],
        [
            (0, 0, 0, 0),
            (0, 0, 0, 0),
            (1, 0, 0, 1),
            (0, 0, 0, 0),
            (0, 0, 0, 0),
            (0, 1, 0, 0.5),
            (0, 0, 0, 0),
            (0, 0, 0, 0),
        ],
    )
    cam = slab_camera()
    plain = render(vol, tf, cam, views="reference")
    split = LayerSettings(max_layers=4, tolerance_px=0.2)
    stop = render(vol, tf, cam, views="reference", layers=split)
    behind = render(vol, tf, cam, views="reference", layers=replace(split, transmittance_floor=1e-6))
    assert stop.layers.count[0, 0, 32, 32] == 1 and behind.layers.count[0, 0, 32, 32] == 2
    # the ray's own colour, opacity and depths still stop at early termination
    assert torch.equal(plain.rgb, behind.rgb) and torch.equal(plain.depth["two_layer"], behind.depth["two_layer"])
    assert behind.layers.alpha[0, 1, 0, 32, 32] > 0.4  # the hidden slab, as seen unoccluded


def test_layer_disparity_fills_unused_slots(peaked_tf, small_camera):
    vol = smooth_random_volume()
    res = render(vol, peaked_tf, small_camera, views="reference", layers=LayerSettings(max_layers=4, tolerance_px=0.05))
    fallback = torch.full((1, 8, 10), -1.0)
    disp, span = layer_disparities(res.layers, fallback, small_camera)
    n = res.layers.count[0, 0]
    for y, x in [(0, 0), (4, 5), (7, 9)]:
        k = int(n[y, x])
        if k == 0:
            assert torch.all(disp[:, 0, y, x] == -1.0)
        else:
            assert torch.all(disp[k:, 0, y, x] == disp[k - 1, 0, y, x])
            assert torch.all(span[:k, 1, y, x] >= disp[:k, 0, y, x] - 1e-5)  # near end: larger disparity
            assert torch.all(span[:k, 0, y, x] <= disp[:k, 0, y, x] + 1e-5)


def test_bad_layer_settings_fail_clearly(peaked_tf, small_camera):
    bad = [({"max_layers": 9}, "layers must be"), ({"tolerance_px": 0}, "tolerance_px"),
           ({"transmittance_floor": 1.5}, "transmittance_floor"), ({"warp": "magic"}, "layer warp")]  # fmt: skip
    for kwargs, msg in bad:
        with pytest.raises(ValueError, match=msg):
            LayerSettings(**kwargs)
    with pytest.raises(ValueError, match="layers must be"):
        synthesise(smooth_random_volume(), peaked_tf, small_camera, layers=0)
    assert inverse_depth_tolerance(small_camera.with_(baseline=0.0), 0.5) == float("inf")


def test_lfnet_synth_layers_writes_the_layer_stages(tmp_path):
    from lfnet.cli.synth import synth
    from lfnet.config.hydra import compose

    tiny = ["volume.shape=[24,24,24]", "camera.width=24", "camera.height=20", "camera.rows=3", "camera.cols=4"]
    synth(compose("synth", [*tiny, f"out={tmp_path}", "layers=3", "tf.preset=head_mixed", "gif=false"]))
    t = json.loads((tmp_path / "timings.json").read_text())
    assert "layers" in t and t["layer_count"]["max"] == 3 and sum(t["layer_count"]["histogram"]) == 24 * 20
    with pytest.raises(ValueError, match="unknown layering setting"):
        synth(compose("synth", [*tiny, f"out={tmp_path}", "layers=2", "+layering.depth=3"]))


_MEMORY_PROBE = """
import resource, sys, torch
from lfnet.camera import LightFieldCamera
from lfnet.synthesis.pipeline import synthesise
sys.path.insert(0, {root!r})
from tests.test_layers import slab_scene
vol, tf = slab_scene()
cam = LightFieldCamera(rows=8, cols=8, baseline=0.006, width=512, height=512)
res = synthesise(vol, tf, cam, layers={K}, layering=None)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024, int(res.layers.count.max()) if res.layers else 1)
"""


@pytest.mark.slow
def test_eight_layers_at_512_stay_within_a_memory_bound():
    """K = 8 at 512², 8×8: the layer tables and the splat's entries are O(H·W·K); the peak stays well below what
    keeping every sample of every ray would take (measured in fresh processes against K = 1)."""
    import pathlib

    root = str(pathlib.Path(__file__).resolve().parents[1])
    peak = {}
    for K in (1, 8):
        out = subprocess.run([sys.executable, "-c", _MEMORY_PROBE.format(root=root, K=K)], capture_output=True,
                             text=True, check=True, cwd=root)  # fmt: skip
        peak[K] = int(out.stdout.split()[-2])
    extra = peak[8] - peak[1]
    assert extra < 600, peak  # MB beyond single-depth synthesis; measured: +321 MB (the light field is 192 MB)


def test_sweep_has_layer_and_baseline_points_scored_against_their_own_light_field(tmp_path):
    from lfnet.config.hydra import compose
    from lfnet.evaluation.sweep import run_sweep

    sweep = compose("eval", ["speed_accuracy=fast"]).speed_accuracy
    sweep.scenes[0].volume.shape = [24, 24, 24]
    sweep.scenes[0].tf.preset = "head_mixed"
    sweep.base.size, sweep.raycast.step_voxels, sweep.oracle = 16, [0.5], []
    sweep.axes = {"layers": [4], "baseline": [4]}
    sweep.extra = [{"baseline": 4, "layers": 4}]
    res = run_sweep(sweep, tmp_path, log=lambda *a: None)
    by = {p["label"]: p for p in res["points"]}
    assert {"base", "4 layers", "baseline 4×", "baseline 4×, 4 layers"} <= set(by)
    assert by["4 layers"]["comparable"] and not by["baseline 4×"]["comparable"]
    assert res["points"].index(by["baseline 4×"]) not in res["pareto_front"]
    # the wide-baseline points are scored against the wide-baseline light field: the same truth for both
    assert by["baseline 4×"]["psnr"] < by["base"]["psnr"]
    assert set(by["4 layers"]["scenes"][0]["stages_ms"]) >= {"layers", "warp", "total"}
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    assert "layers" in rows[0].split(",") and "baseline" in rows[0].split(",")
