"""The warp in the browser (issue #29): the ``reference`` frame of the protocol (fast, in-process) and (slow) the
page's WebGL2 warp in headless Chromium against the Python warp, the preview a drag paints before the server
answers, and the fallback for a page without WebGL2."""

from __future__ import annotations

import io
import json
import zlib
from dataclasses import replace

import numpy as np
import pytest
import torch

from lfnet.images import quantise
from lfnet.serve.protocol import ProtocolError, parse_message
from lfnet.synthesis.layered_warp import warp_layers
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
    assert header["type"] == "frame", header
    n = len(header["payloads"]) if header["stage"] == "reference" else 1
    return header, [ws.receive_bytes() for _ in range(n)]


def decode_payloads(header: dict, blobs: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """``(rgba [N, K, H, W, 4] uint8, disparity [N, K, H, W] float32)`` of a reference frame."""
    from PIL import Image

    N, K, H, W = len(header["reference_views"]), header["layers"], header["height"], header["width"]
    rgba = np.zeros((N, K, H, W, 4), np.uint8)
    disp = np.zeros((N, K, H, W), np.float32)
    for entry, blob in zip(header["payloads"], blobs, strict=True):
        assert entry["bytes"] == len(blob)
        i, k = entry["reference"], entry["layer"]
        if entry["kind"] == "color":
            img = np.asarray(Image.open(io.BytesIO(blob)).convert("RGBA"))
            rgba[i, k] = img
        else:
            assert entry["format"] == "f16" and entry["encoding"] == "deflate"
            disp[i, k] = np.frombuffer(zlib.decompress(blob), "<f2").reshape(H, W).astype(np.float32)
    return rgba, disp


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
    ],
)
def test_bad_warp_settings_are_refused(payload, match):
    with pytest.raises(ProtocolError, match=match):
        parse_message(json.dumps({"type": "settings", **payload}))


def test_reference_frame_carries_what_the_python_warp_needs(scene):
    """The first frame of ``/ws?warp=client`` is a reference frame whose payloads, warped by
    ``warp_light_field`` with the header's offsets, give the server's own warp (lossless colour; half-precision
    disparity costs < 1/255 here)."""
    with _client(scene) as c, c.websocket_connect("/ws?warp=client&drag_step=0") as ws:
        header, blobs = receive(ws)
        assert header["stage"] == "reference" and header["layers"] == 1 and header["reference_views"] == [4]
        assert [p["kind"] for p in header["payloads"]] == ["color", "disparity"]
        assert header["lod"]["level"] == "full" and header["bytes"] == sum(map(len, blobs))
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
    with _client(scene) as c, c.websocket_connect("/ws?warp=client&drag_step=0&layers=2") as ws:
        header, blobs = receive(ws)
        assert header["layers"] == 2
        assert [(p["kind"], p["layer"], p["format"]) for p in header["payloads"]] == [
            ("color", 0, "png"), ("disparity", 0, "f16"), ("color", 1, "png"), ("disparity", 1, "f16")]  # fmt: skip
        rgba, disp = decode_payloads(header, blobs)
        cast = scene.reference(replace(state, settings=replace(state.settings, layers=2)))
        np.testing.assert_array_equal(rgba[0], quantise(cast.rgba[0]).transpose(0, 2, 3, 1))
        np.testing.assert_allclose(disp[0], cast.disparity[0].numpy(), rtol=1e-3, atol=1e-3)
        # what the page composites: the layered warp's backward method on these layers
        from lfnet.render.layers import Layers

        assert isinstance(cast.render.layers, Layers)
    with _client(scene) as c, c.websocket_connect("/ws?warp=client&drag_step=0&references=2") as ws:
        header, blobs = receive(ws)
        views = header["reference_views"]
        assert len(views) == 2 and len(blobs) == 4
        assert header["warp"]["positions"] == [[v // 3, v % 3] for v in views]
        assert all(header["warp"]["nearest"][v] == i for i, v in enumerate(views))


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


def python_layered_warp(rgba_u8: np.ndarray, disp: np.ndarray, grid, ref_index, background) -> torch.Tensor:
    """The Python side of the page's layered warp: ``warp_layers(method="backward")`` on the decoded layers."""
    from lfnet.render.layers import Layers

    K, H, W, _ = rgba_u8.shape
    f = torch.from_numpy(rgba_u8.astype(np.float32) / 255).permute(0, 3, 1, 2)  # [K, 4, H, W]
    alpha = f[:, 3:]
    layers = Layers(colour=f[None, :, :3], alpha=alpha[None], depth=torch.ones(1, K, 1, H, W),
                    near=torch.ones(1, K, 1, H, W), far=torch.ones(1, K, 1, H, W),
                    count=torch.full((1, 1, H, W), K, dtype=torch.int32))  # fmt: skip
    d = torch.from_numpy(disp)[:, None]
    return warp_layers(layers, d, grid, ref_index, 0, background, method="backward")
