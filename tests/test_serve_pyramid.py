"""lfnet-serve on an OME-Zarr pyramid (issue #37, part 4): the coarse level resident and shown while the user drags,
the finer level of the region in view read (once per level and region) when they hold still or zoom in, every frame
header naming the level it was made from, and the exact frame still ``lfnet.render`` of the volume it came from."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.io.ome_zarr import write_ome_zarr
from lfnet.render import RenderSettings, render
from lfnet.serve.protocol import Settings
from lfnet.serve.pyramid import PyramidSource
from lfnet.serve.scene import LiveScene
from lfnet.transfer import TransferFunction

from .test_client_warp import _client, receive
from .test_serve import quantised, tiny_scene, views_of

SIDE = 32  # the views: 32² of 3×3 (a pixel of 0.023 at the volume's front: level 0 of 64³; 16² drags: level 1)


@pytest.fixture(scope="module")
def pyramid(tmp_path_factory):
    from data_gen.phantoms import head

    raw = np.rint(head(seed=0, shape=(64, 64, 64)).numpy() * 3000).astype(np.uint16)
    return write_ome_zarr(raw, tmp_path_factory.mktemp("pyr") / "head.ome.zarr", chunk=16)  # 64³, 32³, 16³


def _camera(distance: float = 1.9) -> LightFieldCamera:
    return LightFieldCamera.looking_at_volume(distance=distance, rows=3, cols=3, width=SIDE, height=SIDE, baseline=0.02,
                                              fov_deg=30.0)  # fmt: skip


def _scene(path, memory_budget=None, distance: float = 1.9, **settings) -> LiveScene:
    cam = _camera(distance)
    s = Settings(format="png", **settings)
    source = PyramidSource.open(path, cam, drag_scale=s.drag_scale, memory_budget=memory_budget)
    return LiveScene(source.coarse, TransferFunction.preset("ct_skin"), cam, RenderSettings(), settings=s,
                     source=source)  # fmt: skip


def _until_exact(ws) -> list[tuple[dict, list[bytes]]]:
    frames = [receive(ws)]
    while frames[-1][0]["stage"] != "exact":
        frames.append(receive(ws))
    return frames


def _name(h: dict) -> str:
    return "drag" if h.get("lod", {}).get("level") == "drag" else h["stage"]


def test_the_coarse_level_opens_and_the_still_view_reads_the_finer_one(pyramid):
    scene = _scene(pyramid)
    src = scene.source
    assert src.coarse.meta["pyramid"]["level"] == 1 and src.coarse.shape == (32, 32, 32)  # the 16² drag's level
    assert src.reads == 0  # nothing but the coarse level read to start
    state = scene.initial_state()
    cam = scene.camera(state.pose)
    fine = scene.volume_for(state, "still")
    assert fine.meta["pyramid"]["level"] == 0 and src.reads == 1
    assert scene.volume_for(state, "drag") is src.coarse
    # the same pose again, a small move inside the region: the same volume, not read again
    assert scene.volume_for(state, "still") is fine
    nudged = replace(state, pose=replace(state.pose, azimuth=0.5))
    assert scene.volume_for(nudged, "still") is fine and src.reads == 1
    # every level in the same place, with the same opacity unit: the same picture, as bright, from either level
    assert fine.unit_distance == src.coarse.unit_distance
    a = render(src.coarse, state.tf, cam, views=[4], settings=scene.render_settings).rgb
    b = render(fine, state.tf, cam, views=[4], settings=scene.render_settings).rgb
    assert abs(float(a.mean() - b.mean())) < 0.01 * float(b.mean())  # (level 1's own voxel as the unit: 4.9 %)


def test_client_warp_drags_on_the_coarse_level_and_holds_still_on_the_finer_one(pyramid):
    """Client warp: the drag reference at level 1, the full reference, refined and exact frames at level 0 (the whole
    volume in view: no region), the exact frame ``lfnet.render`` of the level-0 volume the server used, which it read
    once for all three still frames."""
    scene = _scene(pyramid)
    with _client(scene) as c, c.websocket_connect("/ws?warp=client&recast=0.2") as ws:
        frames = _until_exact(ws)
    levels = [(_name(h), h["level"], h.get("region")) for h, _ in frames]
    assert levels == [("drag", 1, None), ("reference", 0, None), ("refined", 0, None), ("exact", 0, None)]
    state = scene.initial_state()
    fine = scene.volume_for(state, "still")
    assert scene.source.reads == 1
    truth = render(fine, state.tf, scene.camera(state.pose), views="all", settings=scene.render_settings).rgb
    h, blobs = frames[-1]
    np.testing.assert_array_equal(views_of(h, blobs[0]), quantised(truth))
    assert h["reused_fraction"] > 1 / 9 - 1e-9  # the full reference view (of the same volume) was not cast again


def test_server_warp_warps_on_the_coarse_level_then_refines_and_casts_exactly_on_the_finer(pyramid):
    scene = _scene(pyramid)
    with _client(scene) as c, c.websocket_connect("/ws?warp=server&recast=0.2") as ws:
        frames = _until_exact(ws)
    assert [(h["stage"], h["level"]) for h, _ in frames] == [("warp", 1), ("refined", 0), ("exact", 0)]
    state = scene.initial_state()
    fine = scene.volume_for(state, "still")
    truth = render(fine, state.tf, scene.camera(state.pose), views="all", settings=scene.render_settings).rgb
    h, blobs = frames[-1]
    np.testing.assert_array_equal(views_of(h, blobs[0]), quantised(truth))
    # the warp's reference view was cast from the coarse level: the exact stage does not reuse it
    assert h["reused_fraction"] == pytest.approx(frames[1][0]["recast_fraction"] * 8 / 9 + 1 / 9, abs=1e-9)


def test_known_exact_refuses_pixels_cast_from_another_volume(pyramid):
    scene = _scene(pyramid)
    state = scene.initial_state()
    warped = scene.warp(state)  # the coarse level, with the exact stage's own render settings
    assert warped.volume is scene.source.coarse
    assert scene.known_exact(state, warped)[0].numel() == 0
    refined = scene.refine(state, warped)  # synthesised anew on the finer level, not from the coarse cast
    assert refined.volume is scene.volume_for(state, "still")
    flat, rgb = scene.known_exact(state, refined)
    hw = SIDE * SIDE
    assert torch.isin(torch.arange(4 * hw, 5 * hw), flat).all()  # its reference view
    truth = render(refined.volume, state.tf, scene.camera(state.pose), views="all", settings=scene.render_settings)
    np.testing.assert_array_equal(rgb.numpy(), truth.rgb.reshape(9, 3, hw).permute(0, 2, 1).reshape(-1, 3)[flat])
    # the same on a volume that is not a pyramid: its warp's reference view is the exact stage's
    plain = tiny_scene()
    s0 = plain.initial_state()
    assert plain.known_exact(s0, plain.warp(s0))[0].numel() == plain.base_camera.width * plain.base_camera.height


def _after(ws, seq: int) -> list[tuple[dict, list[bytes]]]:
    """The frames of the state that message ``seq`` made, to its exact frame."""
    frames = _until_exact(ws)
    while frames[0][0]["seq"] != seq:
        frames = _until_exact(ws)
    return frames


ZOOMED = 0.7  # the eye 0.2 from the volume's front: the views' frusta miss a rim of 5 voxels in y and x


def test_zooming_in_reads_the_region_in_view_once(pyramid):
    """The wheel zooms in before the first view is held still: the drag frames stay on the coarse level, the still
    ones show level 0's region in view, read once (the same pose again reads nothing); zoomed out, the whole of
    level 0 is read (both are kept: a zoom back in reads nothing)."""
    scene = _scene(pyramid)
    region = [[0, 64], [5, 59], [5, 59]]
    with _client(scene, refine_after_ms=300) as c, c.websocket_connect("/ws?warp=client&recast=0") as ws:
        first, _ = receive(ws)
        ws.send_json({"type": "camera", "distance": ZOOMED, "seq": 1})
        assert (_name(first), first["level"]) == ("drag", 1)
        frames = _after(ws, 1)
        assert [(_name(h), h["level"], h.get("region")) for h, _ in frames] == [
            ("drag", 1, None), ("reference", 0, region), ("exact", 0, region)]  # fmt: skip
        assert scene.source.reads == 1
        ws.send_json({"type": "camera", "distance": ZOOMED, "seq": 2})  # the same pose again: nothing read
        assert [h.get("region") for h, _ in _after(ws, 2)] == [None, region, region]
        assert scene.source.reads == 1 and scene.source.hits >= 2
        ws.send_json({"type": "camera", "distance": 1.9, "seq": 3})  # zoomed out: the whole of level 0
        assert [(h["level"], h.get("region")) for h, _ in _after(ws, 3)] == [(1, None), (0, None), (0, None)]
        assert scene.source.reads == 2
    zoomed = replace(scene.initial_state(), pose=replace(scene.initial_state().pose, distance=ZOOMED))
    assert scene.volume_for(zoomed, "still").meta["pyramid"]["level"] == 0 and scene.source.reads == 2  # (held)


def test_the_finer_read_stays_within_the_memory_budget(pyramid):
    """2 MB: a quarter for the chunk cache, the coarse 32³ (128 KiB as float32); level 0's whole (64³: 1.5 MB held
    and decoded) does not fit what is left, the zoomed region (64×54×54: 1.1 MB) does."""
    budget = 2_000_000
    scene = _scene(pyramid, memory_budget=budget)
    src = scene.source
    state = scene.initial_state()
    assert scene.volume_for(state, "still") is src.coarse and src.reads == 0  # the whole view's level 0: too big
    zoomed = replace(state, pose=replace(state.pose, distance=ZOOMED))
    fine = scene.volume_for(zoomed, "still")
    assert fine.meta["pyramid"]["level"] == 0 and fine.shape == (64, 54, 54) and src.reads == 1
    assert src.held_bytes() + 2 * fine.data.numel() <= budget - src.pyramid.cache.limit


def test_a_volume_that_is_not_a_pyramid_keeps_today_s_frames():
    scene = tiny_scene()
    assert scene.source is None and scene.volume_for(scene.initial_state(), "still") is scene.volume
    with _client(scene) as c, c.websocket_connect("/ws?warp=client&recast=0.2") as ws:
        frames = _until_exact(ws)
    assert all("level" not in h and "region" not in h for h, _ in frames)


def test_lfnet_serve_config_opens_a_pyramid_at_its_coarse_level(pyramid):
    from lfnet.config.hydra import compose
    from lfnet.serve.run import build_scene

    cfg = compose("serve", [f"volume.path={pyramid}", f"camera.width={SIDE}", f"camera.height={SIDE}",
                            "camera.rows=3", "camera.cols=3"])  # fmt: skip
    scene = build_scene(cfg)
    assert scene.source is not None and scene.volume is scene.source.coarse
    still = scene.volume_for(scene.initial_state(), "still")
    assert scene.volume.meta["pyramid"]["level"] == 1 and still.meta["pyramid"]["level"] == 0
    pinned = build_scene(compose("serve", [f"volume.path={pyramid}", "volume.level=2", "camera.width=16",
                                           "camera.height=16", "camera.rows=3", "camera.cols=3"]))  # fmt: skip
    assert pinned.source is None and pinned.volume.meta["pyramid"]["level"] == 2  # a pinned level: today's path
