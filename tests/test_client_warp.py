"""The warp in the browser (issue #29): the ``reference`` frame of the protocol (fast, in-process) and (slow) the
page's WebGL2 warp in headless Chromium against the Python warp, the preview a drag paints before the server
answers, and the fallback for a page without WebGL2."""

from __future__ import annotations

import io
import json
import zlib
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import pytest
import torch

from lfnet.images import quantise
from lfnet.serve.protocol import ProtocolError, parse_message
from lfnet.synthesis.layered_warp import layer_disparities, warp_layers
from lfnet.synthesis.warp import warp_light_field

from .test_serve import tiny_scene


@pytest.fixture(scope="module")
def scene():
    return tiny_scene()


def _client(scene, refine_after_ms=20.0):
    from starlette.testclient import TestClient

    from lfnet.serve.app import create_app

    return TestClient(create_app(scene, refine_after_ms=refine_after_ms))


def receive(ws) -> tuple[dict, list[bytes]]:
    """One frame: its header and its binary messages (one for a quilt, one per payload for a reference frame)."""
    header = ws.receive_json()
    while header["type"] == "progress":  # the exact stage's chunks (client-warp sessions)
        assert 0 < header["done"] <= header["total"]
        header = ws.receive_json()
    assert header["type"] == "frame", header
    n = len(header["payloads"]) if header["stage"] == "reference" else 1
    return header, [ws.receive_bytes() for _ in range(n)]


def decode_payloads(header: dict, blobs: list[bytes], splat: bool = False):
    """``(rgba [N, K, H, W, 4] uint8, disparity [N, K, H, W] float32)`` of a reference frame; ``splat``: also
    ``span [N, K, 2, H, W]`` float32 and ``count [N, H, W]`` uint8 (layers)."""
    from PIL import Image

    N, K, H, W = len(header["reference_views"]), header["layers"], header["height"], header["width"]
    rgba = np.zeros((N, K, H, W, 4), np.uint8)
    disp = np.zeros((N, K, H, W), np.float32)
    span = np.zeros((N, K, 2, H, W), np.float32)
    count = np.zeros((N, H, W), np.uint8)
    for entry, blob in zip(header["payloads"], blobs, strict=True):
        assert entry["bytes"] == len(blob)
        i, k = entry["reference"], entry["layer"]
        if entry["kind"] == "color":
            img = np.asarray(Image.open(io.BytesIO(blob)).convert("RGBA"))
            rgba[i, k] = img
        elif entry["kind"] == "count":
            assert entry["format"] == "u8" and entry["encoding"] == "deflate"
            count[i] = np.frombuffer(zlib.decompress(blob), np.uint8).reshape(H, W)
        else:
            assert entry["format"] == "f16" and entry["encoding"] == "deflate"
            halves = np.frombuffer(zlib.decompress(blob), "<f2").astype(np.float32)
            if entry["kind"] == "span":
                span[i, k] = halves.reshape(2, H, W)
            else:
                disp[i, k] = halves.reshape(H, W)
    return (rgba, disp, span, count) if splat else (rgba, disp)


# ------------------------------------------------------------------------------------ protocol
@pytest.mark.parametrize(
    ("payload", "match"),
    [
        ({"warp": "gpu"}, "warp must be 'client' or 'server'"),
        ({"warp": 1}, "warp must be"),
        ({"drag_step": -1}, r"drag_step must be a number of voxels in \[0, 8\]"),
        ({"drag_step": 9}, "drag_step must be"),
        ({"drag_step": "1"}, "drag_step must be"),
        ({"drag_step": True}, "drag_step must be"),
        ({"drag_scale": 0.1}, r"drag_scale must be a fraction in \[0.125, 1\]"),
        ({"drag_scale": 2}, "drag_scale must be"),
        ({"warp_budget_ms": 0}, r"warp_budget_ms must be null or a number of ms in \[1, 60000\]"),
        ({"refined_budget_ms": "fast"}, "refined_budget_ms must be null or a number of ms"),
        ({"refined_budget_ms": float("inf")}, "not a number JSON allows|refined_budget_ms must be"),
    ],
)
def test_bad_warp_settings_are_refused(payload, match):
    with pytest.raises(ProtocolError, match=match):
        parse_message(json.dumps({"type": "settings", **payload}))


def test_reference_frame_carries_what_the_python_warp_needs(scene):
    """The first frame of ``/ws?warp=client`` is a reference frame whose payloads, warped by
    ``warp_light_field`` with the header's offsets, give the server's own warp (lossless colour; half-precision
    disparity costs < 1/255 here)."""
    with _client(scene) as c, c.websocket_connect("/ws?warp=client&drag_step=0&drag_scale=1") as ws:
        header, blobs = receive(ws)
        assert header["stage"] == "reference" and header["layers"] == 1 and header["reference_views"] == [4]
        assert [p["kind"] for p in header["payloads"]] == ["color", "disparity"]
        assert header["lod"]["level"] == "full" and header["bytes"] == sum(map(len, blobs))
        # nothing optional between an input and its reference frame: no prediction, no check (DESIGN §8)
        assert "predicted" not in header and "check" not in header
        assert header["warp"]["nearest"] == [0] * 9 and header["warp"]["positions"] == [[1, 1]]
        rgba, disp = decode_payloads(header, blobs)
        state = scene.initial_state()
        exact = scene.warp(state)
        np.testing.assert_array_equal(rgba[0, 0, ..., :3], quantise(exact.reference).transpose(1, 2, 0))
        np.testing.assert_allclose(disp[0, 0], exact.disparity[0].numpy(), rtol=1e-3, atol=1e-3)
        ref = torch.from_numpy(rgba[0, 0, ..., :3].transpose(2, 0, 1).astype(np.float32) / 255)[None]
        lf = warp_light_field(ref, torch.from_numpy(disp[0, 0])[None, None], grid=(3, 3))[0]
        want = warp_light_field(torch.from_numpy(quantise(exact.reference).astype(np.float32) / 255)[None],
                                exact.disparity[None], grid=(3, 3))[0]  # fmt: skip
        assert float((lf - want).abs().max()) < 1 / 255
        # the depth model turns the disparity back into the eye depth the marcher reported
        a, b = header["warp"]["depth"]["alpha"], header["warp"]["depth"]["beta"]
        met = exact.zbuffer[0] < 1
        z = a / (exact.disparity[0][met] + b)
        from lfnet.synthesis.disparity import zbuffer_to_eye

        cam = scene.camera(state.pose)
        np.testing.assert_allclose(z.numpy(), zbuffer_to_eye(exact.zbuffer[0][met], cam.near, cam.far).numpy(),
                                   rtol=1e-4)  # fmt: skip


def test_drag_answers_with_a_cheap_reference_then_full_then_refined_and_exact(scene):
    with _client(scene) as c, c.websocket_connect("/ws?warp=client") as ws:
        first, _ = receive(ws)
        assert first["lod"]["level"] == "drag" and first["lod"]["step_voxels"] == pytest.approx(1.0)
        # half the resolution: the disparity is in the small camera's pixels (half the full one's)
        assert (first["width"], first["height"], first["lod"]["scale"]) == (12, 12, 0.5)
        stages = [(first["stage"], first["lod"]["level"])]
        while stages[-1][0] != "exact":
            h, _ = receive(ws)
            stages.append((h["stage"], h.get("lod", {}).get("level")))
        assert stages == [("reference", "drag"), ("reference", "full"), ("refined", None), ("exact", None)]
        # a camera message: again a drag-level reference first, for its seq
        ws.send_json({"type": "camera", "azimuth": 20.0, "seq": 5})
        h, _ = receive(ws)
        while h["seq"] != 5:
            h, _ = receive(ws)
        assert h["stage"] == "reference" and h["lod"]["level"] == "drag" and h["camera"]["azimuth"] == 20.0
        # server warp for this client from now on: warp quilts again
        ws.send_json({"type": "settings", "warp": "server", "seq": 6})
        h, blobs = receive(ws)
        while h["seq"] != 6:
            h, blobs = receive(ws)
        assert h["stage"] == "warp" and len(blobs) == 1


def test_layers_and_references_travel_as_payloads(scene):
    state = scene.initial_state()
    with _client(scene) as c, c.websocket_connect("/ws?warp=client&drag_step=0&drag_scale=1&layers=2") as ws:
        header, blobs = receive(ws)
        assert header["layers"] == 2
        assert [(p["kind"], p["layer"], p["format"]) for p in header["payloads"]] == [
            ("color", 0, "png"), ("disparity", 0, "f16"), ("span", 0, "f16"), ("color", 1, "png"),
            ("disparity", 1, "f16"), ("span", 1, "f16"), ("count", None, "u8")]  # fmt: skip
        rgba, disp, span, count = decode_payloads(header, blobs, splat=True)
        cast = scene.reference(replace(state, settings=replace(state.settings, layers=2)))
        np.testing.assert_array_equal(rgba[0], quantise(cast.rgba[0]).transpose(0, 2, 3, 1))
        np.testing.assert_allclose(disp[0], cast.disparity[0].numpy(), rtol=1e-3, atol=1e-3)
        # the splat's inputs: each layer's far/near disparity, the layer counts, the range the page searches
        lay = cast.render.layers
        np.testing.assert_array_equal(count[0], lay.count[0, 0].numpy())
        _, want_span = layer_disparities(lay, cast.disparity[0][:1], cast.camera)
        np.testing.assert_allclose(span[0], want_span.numpy(), rtol=1e-3, atol=1e-3)
        w = header["warp"]
        assert w["layer_warp"] == scene.layering.warp == "splat" and w["merge"] == pytest.approx(0.0)
        used = np.arange(2)[:, None, None] < count[0][None]
        assert w["ranges"][0] == [float(disp[0][used].min()), float(disp[0][used].max())]
        # what the page composites: the layered warp's backward method on these layers
        from lfnet.render.layers import Layers

        assert isinstance(cast.render.layers, Layers)
    with _client(scene) as c, c.websocket_connect("/ws?warp=client&drag_step=0&drag_scale=1&references=2") as ws:
        header, blobs = receive(ws)
        views = header["reference_views"]
        assert len(views) == 2 and len(blobs) == 4
        assert header["warp"]["positions"] == [[v // 3, v % 3] for v in views]
        assert all(header["warp"]["nearest"][v] == i for i, v in enumerate(views))


def test_the_exact_stage_reuses_the_reference_views_and_the_re_cast_pixels(scene):
    """Client warp, with layers: the exact frame is ``lfnet.render`` of every view pixel for pixel, though it cast
    only the rays that the full reference frame (its views) and the refined frame (its re-cast pixels) had not."""
    from lfnet.render import render

    from .test_serve import quantised, views_of

    with _client(scene) as c, c.websocket_connect("/ws?warp=client&layers=2&recast=0.2") as ws:
        frames = {}
        while "exact" not in frames:
            h, blobs = receive(ws)
            frames[h["stage"] if h.get("lod", {}).get("level") != "drag" else "drag"] = (h, blobs)
    state = scene.initial_state()
    truth = render(scene.volume, state.tf, scene.camera(state.pose), views="all", settings=scene.render_settings).rgb
    np.testing.assert_array_equal(views_of(frames["exact"][0], frames["exact"][1][0]), quantised(truth))
    refined = frames["refined"][0]["recast_fraction"]
    assert refined > 0.1
    assert frames["exact"][0]["reused_fraction"] == pytest.approx(1 / 9 + 8 / 9 * refined, abs=1e-9)


def test_known_exact_takes_nothing_cast_at_another_level_or_pose(scene):
    state = scene.initial_state()
    drag = scene.reference(state, "drag")
    flat, _ = scene.known_exact(state, drag)
    assert flat.numel() == 0  # a coarser step and a smaller camera: not the exact stage's rays
    full = scene.reference(state, "full")
    moved = replace(state, pose=replace(state.pose, azimuth=10.0))
    assert scene.known_exact(moved, full)[0].numel() == 0  # another pose
    flat, rgb = scene.known_exact(state, full)
    hw = full.camera.height * full.camera.width
    assert flat.tolist() == list(range(4 * hw, 5 * hw))  # the reference view (4 of 3×3), every pixel
    assert torch.equal(rgb, full.render.rgb[0].reshape(3, hw).T)
    chunks = scene.exact_chunks(state, flat)
    rest = torch.cat(chunks)
    assert rest.numel() == 8 * hw and not bool(torch.isin(rest, flat).any())
    # a synthesis' re-cast pixels count only when it is the one just returned (``fresh``): they sit in the warp
    # buffer every client shares, which the next synthesis overwrites
    refined = scene.refine(replace(state, settings=replace(state.settings, recast=0.2)), full)
    assert refined.recast_pixels.numel() > 0
    assert scene.known_exact(state, full, refined)[0].numel() == hw
    with_fresh, _ = scene.known_exact(state, full, refined, fresh=refined)
    assert with_fresh.numel() == hw + refined.recast_pixels.numel()


def test_bad_query_settings_get_an_error_and_close(scene):
    from starlette.websockets import WebSocketDisconnect

    with _client(scene) as c, c.websocket_connect("/ws?warp=gpu") as ws:
        msg = ws.receive_json()
        assert msg["type"] == "error" and "warp must be" in msg["message"]
        with pytest.raises(WebSocketDisconnect):
            ws.receive_json()


def test_page_config_has_the_camera_for_reprojection(scene):
    with _client(scene) as c:
        cfg = c.get("/config").json()
    cam = scene.base_camera
    np.testing.assert_allclose(cfg["camera"]["eye"], cam.eye)
    np.testing.assert_allclose(cfg["camera"]["forward"], cam.forward)
    assert cfg["depth"]["alpha"] == pytest.approx(cam.baseline * cam.focal_px)


def test_reading_every_layer_slot_is_the_backward_layered_warp():
    """The page's shader reads all K layer slots of every pixel; the backward method reads only the slots some
    pixel within reach uses. Unused slots are transparent, so the two agree (the page needs no layer count)."""
    from lfnet.render import LayerSettings, RenderSettings
    from lfnet.serve.scene import LiveScene

    from .test_layers import slab_camera, slab_scene

    vol, tf = slab_scene()
    scene = LiveScene(vol, tf, slab_camera(size=32), RenderSettings(), layering=LayerSettings(tolerance_px=0.05))
    state = scene.initial_state()
    K = 3
    cast = scene.reference(replace(state, settings=replace(state.settings, layers=K)))
    lay = cast.render.layers
    assert int(lay.count.max()) == 2 and int(lay.count.min()) < K  # two slabs: the third slot is never used
    cam, d = cast.camera, cast.disparity[0][:, None]
    assert torch.equal(cast.rgba[0, :, :3], lay.colour[0]) and torch.equal(cast.rgba[0, :, 3:], lay.alpha[0])
    want = warp_layers(lay, d, cam.grid, cam.reference_index, 1, (0.0, 0.0, 0.0), method="backward")
    every = replace(lay, count=torch.full_like(lay.count, K))
    got = warp_layers(every, d, cam.grid, cam.reference_index, 1, (0.0, 0.0, 0.0), method="backward")
    assert float((got - want).abs().max()) < 1e-6
    assert float((want - warp_layers(lay, d, cam.grid, cam.reference_index, 1, method="splat")).abs().max()) > 0


# ------------------------------------------------------------------------------------ the page in Chromium
def _server(tmp_path, *extra):
    from .test_serve import _start_server

    return _start_server("volume.shape=[32,32,32]", "camera.width=48", "camera.height=40", "camera.rows=3",
                         "camera.cols=4", "refine_after_ms=100", f"hydra.run.dir={tmp_path}", *extra,
                         timeout=300)  # fmt: skip


@contextmanager
def _page(tmp_path, shot: str, *extra: str, scene: tuple[str, ...] | None = None):
    """``(driver, url)``: a server (``_server``'s scene with ``extra``, or the overrides ``scene`` in full) and a
    headless Chromium, both stopped afterwards; a failure saves the screenshot ``shot`` into ``tmp_path``."""
    from .browser import chromium
    from .test_serve import _start_server

    if scene is None:
        proc, url = _server(tmp_path, *extra)
    else:
        proc, url = _start_server(*scene, f"hydra.run.dir={tmp_path}", timeout=300)
    try:
        with chromium(screenshot_on_failure=tmp_path / shot) as drv:
            yield drv, url
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _held(drv, cond: str, seconds=120.0):
    from .browser import wait_for

    return wait_for(drv, f"const r = lfServe.reference, h = lfServe.header; return !!(r && h && ({cond}))", seconds)


@pytest.mark.slow
def test_page_warp_matches_the_python_warp_one_reference_two_layers_two_references(tmp_path):
    """The page's views (readPixels) against ``warp_light_field`` / the layered warp on the very texels and half
    floats the shader reads, ≥ 45 dB; the page's orbit camera is the server's."""
    from .browser import wait_for
    from .page_warp import agreement_db, page_inputs, page_views, python_views

    with _page(tmp_path, "page-warp.png", "refine_steps=2") as (drv, url):
        drv.get(url)
        wait_for(drv, "return document.body.dataset.warp === 'client' && lfServe.reference", 120)
        assert drv.execute_script("return lfServe.renderer")  # WebGL's RENDERER string (SwiftShader here)
        cases = [("one reference", {}, 1, 1, None), ("two layers", {"layers": 2}, 2, 1, "splat"),
                 ("two layers", {"layers": 2}, 2, 1, "backward"), ("three layers", {"layers": 3}, 3, 1, "splat"),
                 ("two references", {"layers": 1, "references": 2}, 1, 2, None)]  # fmt: skip
        for i, (name, settings, K, N, method) in enumerate(cases):
            seq = 100 + i
            drv.execute_script(f"lfServe.send({json.dumps({'type': 'settings', 'seq': seq, **settings})})")
            # the exact frame ends the stages of this state: the reference held is the full-quality one
            _held(drv, f"h.seq === {seq} && h.stage === 'exact' && r.layers === {K} && r.refs.length === {N}")
            ref, inputs = page_inputs(drv)
            assert ref["refineSteps"] == 2
            views = page_views(drv, ref, method=method)
            refs = {r["pos"][0] * ref["grid"][1] + r["pos"][1] for r in inputs}
            want = python_views(ref, inputs, method=method or "backward")
            db, worst = agreement_db(views, want, skip=refs)
            assert db >= 45.0, f"{name} ({method}): {db:.1f} dB (largest difference {worst:.0f}/255)"
            assert worst <= 3, f"{name} ({method}): a pixel {worst:.0f}/255 off"
            if method == "splat":  # the splat is not the backward method on these layers
                other = python_views(ref, inputs, method="backward")
                assert agreement_db(views, other, skip=refs)[0] < db - 3
        # the page's orbit camera (LFWarp.orbitCamera) is lfnet.serve.scene.orbit_camera
        drv.execute_script("lfServe.setPose({azimuth: 35, elevation: -20, distance: 2.3})")
        # read in the same script that sees the reference frame (a refined quilt may replace it next)
        mine = wait_for(
            drv,
            "const h = lfServe.header; if (!h || h.stage !== 'reference' || h.camera.azimuth !== 35) return null;"
            " return [h.warp.view, h.warp.depth,"
            " LFWarp.orbitCamera(lfServe.cfg.camera, h.camera, lfServe.cfg.keep_cone, h.warp.view.focal_px)]",
            120,
        )
        server, depth, page = mine
        for key in ("eye", "right", "up", "forward"):
            np.testing.assert_allclose(page[key], server[key], atol=1e-9)
        for key in ("near", "far"):
            assert page[key] == pytest.approx(server[key])
        assert page["depth"]["alpha"] == pytest.approx(depth["alpha"])
        assert page["depth"]["beta"] == pytest.approx(depth["beta"])
        assert drv.execute_script("return lfServe.errors.length") == 0


@pytest.mark.slow
def test_the_page_splats_layers_as_the_server_does_and_says_so(tmp_path):
    """Layers: the page shows the splat (DESIGN §8), within 40 dB of the server's own splat of the same pose (the
    page's inputs are 8-bit colour and half disparity), clearly closer than its backward method; the status line
    names the warp, the references and the layers; with the splat too slow for the frame, the backward method."""
    from .browser import wait_for
    from .page_warp import agreement_db, page_inputs, page_views, server_views

    with _page(tmp_path, "page-splat.png", "layers=4", "exact=false", "recast=0") as (drv, url):
        drv.get(url)  # no refined or exact quilt: the page keeps showing its own warp of the full reference
        _held(drv, "h.stage === 'reference' && h.lod.level === 'full' && r.layers === 4")
        ref, inputs = page_inputs(drv)
        assert ref["layerWarp"] == "splat"
        refs = {r["pos"][0] * ref["grid"][1] + r["pos"][1] for r in inputs}
        pose = drv.execute_script("return lfServe.header.camera")
        server = server_views(url, pose, {"layers": 4})
        want = torch.from_numpy(server.astype(np.float32) / 255).permute(0, 3, 1, 2)
        splat, _ = agreement_db(page_views(drv, ref, method="splat"), want, skip=refs)
        backward, _ = agreement_db(page_views(drv, ref, method="backward"), want, skip=refs)
        assert splat >= 40.0 and splat > backward + 3, (splat, backward)
        status = drv.execute_script("return document.getElementById('status').textContent")
        assert "page warp: splat" in status and "1 reference" in status and "4 layers" in status, status
        assert drv.execute_script("return document.body.dataset.layerWarp") == "splat"
        for v in (0, 2, 0):  # splat paints of views that search (the reference view's does not): a rate
            drv.execute_script(f"lfServe.setView({v})")
            wait_for(drv, f"const p = lfServe.paints; return p.length && lfServe.view === {v} && "
                          "p[p.length - 1].layerWarp === 'splat'", 30)  # fmt: skip
        assert drv.execute_script("return lfServe.warper.splatEstimate([0])") > 0
        drv.execute_script("lfServe.warper.splatBudgetMs = 0.001; lfServe.setView(2)")  # no splat fits now
        wait_for(drv, "return document.body.dataset.layerWarp === 'backward'", 30)
        status = drv.execute_script("return document.getElementById('status').textContent")
        assert "page warp: backward (the splat would take" in status, status
        assert drv.execute_script("return lfServe.errors.length") == 0


@pytest.mark.slow
def test_a_drag_paints_a_preview_before_the_server_answers(tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains

    from .browser import wait_for

    with _page(tmp_path, "preview.png") as (drv, url):
        drv.get(url)
        wait_for(drv, "return document.body.dataset.stage === 'exact'", 120)
        before = drv.execute_script("return document.getElementById('lf').toDataURL()")
        drv.execute_script("lfServe.hold = true")  # the server's answers wait: only the page can paint
        canvas = drv.find_element("id", "lf")
        ActionChains(drv).move_to_element(canvas).click_and_hold().move_by_offset(40, 0).release().perform()
        last = drv.execute_script("return Math.max(...lfServe.frames.map(f => f.seq || 0), 0)")
        preview = wait_for(drv, "const f = lfServe.frames.filter(f => f.stage === 'preview'); "
                                "return f.length && f[f.length - 1]", 30)  # fmt: skip
        assert preview["latency"] is not None and preview["camera"]["azimuth"] < -5
        assert drv.execute_script("return lfServe.held.length") > 0  # the server did answer: held back
        assert not drv.execute_script(f"return lfServe.frames.some(f => f.stage !== 'preview' && f.seq > {last})")
        assert drv.execute_script("return document.getElementById('lf').toDataURL()") != before
        assert drv.execute_script("return document.getElementById('stage').dataset.stage") == "preview"
        drv.execute_script("lfServe.release()")
        seq = preview["seq"]
        # the held answers decode and the newest wins (a reference, or the exact quilt that followed it)
        wait_for(drv, f"return lfServe.frames.some(f => f.stage !== 'preview' && f.seq >= {seq})", 60)
        wait_for(drv, "return document.body.dataset.stage === 'exact'", 120)
        assert drv.execute_script("return document.getElementById('stage').dataset.stage") == "exact"


@pytest.mark.slow
def test_a_page_without_webgl2_falls_back_to_the_server_warp(tmp_path):
    from .browser import wait_for

    with _page(tmp_path, "fallback.png") as (drv, url):
        drv.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": (
            "const g = HTMLCanvasElement.prototype.getContext; HTMLCanvasElement.prototype.getContext = "
            "function (t, o) { return t === 'webgl2' ? null : g.call(this, t, o); };")})  # fmt: skip
        drv.get(url)
        wait_for(drv, "return document.body.dataset.stage === 'exact'", 120)
        assert drv.execute_script("return [document.body.dataset.warp, lfServe.mode]") == ["server", "server"]
        stages = drv.execute_script("return lfServe.frames.map(f => f.stage)")
        assert stages[0] == "warp" and "reference" not in stages
        drv.execute_script("lfServe.setPose({azimuth: 25})")
        wait_for(drv, "return lfServe.frames.some(f => f.stage === 'warp' && f.camera.azimuth === 25)", 60)
        assert not drv.execute_script("return lfServe.frames.some(f => f.stage === 'preview')")
        assert drv.execute_script("return lfServe.errors.length") == 0


@pytest.mark.slow
def test_the_preview_reprojects_the_reference_to_the_new_pose(tmp_path):
    """At the held pose the preview is the reference itself; 3° away it is closer to the server's fresh reference
    for that pose than the held picture left as it was. (A search that accepted every pixel, ghosts and all, scores
    ~6 dB below the held picture here; larger turns and thin semi-transparent structures: docs/benchmarks.md.)"""
    import base64

    def pixels(text):
        return np.frombuffer(base64.b64decode(text), np.uint8).reshape(64, 64, 4)[..., :3].astype(np.float64)

    def psnr(a, b):
        mse = np.mean(((a - b) / 255.0) ** 2)
        return 99.0 if mse == 0 else 10 * np.log10(1.0 / mse)

    scene = ("volume.shape=[48,48,48]", "camera.width=64", "camera.height=64", "camera.rows=3", "camera.cols=4",
             "exact=false", "recast=0")  # fmt: skip
    with _page(tmp_path, "reproject.png", scene=scene) as (drv, url):
        drv.get(url)
        _held(drv, "h.stage === 'reference' && h.lod.level === 'full'")
        ref = drv.execute_script("return lfServe.cfg.ref[0] * lfServe.cfg.cols + lfServe.cfg.ref[1]")
        held = pixels(drv.execute_script(f"return lfServe.readView({ref})"))
        same = pixels(drv.execute_script(f"return lfServe.readPreview({{}}, {ref})"))
        moved = pixels(drv.execute_script(f"return lfServe.readPreview({{azimuth: 3}}, {ref})"))
        assert psnr(same, held) >= 40.0
        drv.execute_script("lfServe.setPose({azimuth: 3})")
        _held(drv, "h.stage === 'reference' && h.lod.level === 'full' && h.camera.azimuth === 3")
        fresh = pixels(drv.execute_script(f"return lfServe.readView({ref})"))
        assert psnr(moved, fresh) > psnr(held, fresh) + 1.0, (psnr(moved, fresh), psnr(held, fresh))
