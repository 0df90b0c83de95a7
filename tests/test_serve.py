"""lfnet-serve (issue #18): the protocol against the in-process app, the stages' pixels against the synthesis and
the ray cast they claim to be, latest-wins scheduling, bad input, several clients, the real uvicorn address line,
and (slow) the page in headless Chromium."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.images import quantise
from lfnet.lightfield import quilt
from lfnet.render import RenderSettings, render
from lfnet.serve.encode import decode_quilt, encode_quilt, quilt_u8
from lfnet.serve.protocol import ProtocolError, Settings, parse_message
from lfnet.serve.scene import LiveScene, Pose, orbit_camera
from lfnet.synthesis.pipeline import synthesise
from lfnet.transfer import TransferFunction

from .conftest import smooth_random_volume

ROOT = Path(__file__).resolve().parents[1]
GRID = (3, 3)
SIZE = 24


def tiny_scene(**kwargs) -> LiveScene:
    vol = smooth_random_volume(shape=(24, 24, 24))
    tf = TransferFunction.preset("grey_ramp")
    cam = LightFieldCamera.looking_at_volume(distance=1.9, rows=GRID[0], cols=GRID[1], width=SIZE, height=SIZE,
                                             baseline=0.02, fov_deg=30.0)  # fmt: skip
    kwargs.setdefault("settings", Settings(format="png"))
    return LiveScene(vol, tf, cam, RenderSettings(), **kwargs)


@pytest.fixture(scope="module")
def scene() -> LiveScene:
    return tiny_scene()


@pytest.fixture
def client(scene):
    from starlette.testclient import TestClient

    from lfnet.serve.app import create_app

    with TestClient(create_app(scene, refine_after_ms=20)) as c:
        yield c


def receive_frame(ws) -> tuple[dict, bytes]:
    header = ws.receive_json()
    assert header["type"] == "frame", header
    return header, ws.receive_bytes()


def frames_until(ws, stage: str) -> list[tuple[dict, bytes]]:
    """Frames up to and including the first of ``stage``."""
    out = []
    for _ in range(200):
        out.append(receive_frame(ws))
        if out[-1][0]["stage"] == stage:
            return out
    pytest.fail(f"no {stage} frame")


def views_of(header: dict, data: bytes) -> np.ndarray:
    q = header["quilt"]
    return decode_quilt(data, (q["cols"], q["rows"]), (header["width"], header["height"]))


def quantised(lf: torch.Tensor) -> np.ndarray:
    return quantise(lf).transpose(0, 2, 3, 1)  # [V, H, W, 3] uint8


# ------------------------------------------------------------------------------------ pieces
def test_quilt_encoding_matches_lfnet_quilt_and_round_trips():
    lf = torch.rand(6, 3, 5, 7, generator=torch.Generator().manual_seed(0))
    img = quilt_u8(lf, (3, 2))
    expected = quantise(quilt(lf, (2, 3), 3, 2)).transpose(1, 2, 0)
    np.testing.assert_array_equal(img, expected)
    np.testing.assert_array_equal(decode_quilt(encode_quilt(lf, (3, 2), "png"), (3, 2), (7, 5)), quantised(lf))
    jpeg = decode_quilt(encode_quilt(lf, (3, 2), "jpeg", 95), (3, 2), (7, 5))
    assert jpeg.shape == (6, 5, 7, 3)
    with pytest.raises(ValueError, match="holds 4 RGB views"):
        quilt_u8(lf, (2, 2))


def test_orbit_camera_moves_around_the_target():
    base = LightFieldCamera.looking_at_volume(distance=2.0, rows=3, cols=3, width=8, height=8)
    same = orbit_camera(base, Pose(0.0, 0.0, 2.0))
    np.testing.assert_allclose(same.eye, base.eye, atol=1e-12)
    np.testing.assert_allclose(same.up, base.true_up, atol=1e-12)
    right = orbit_camera(base, Pose(90.0, 0.0, 2.0))
    np.testing.assert_allclose(right.eye, 2.0 * base.right, atol=1e-12)  # positive azimuth: the camera moves right
    up = orbit_camera(base, Pose(0.0, 30.0, 3.0))
    assert up.eye[1] == pytest.approx(3.0 * math.sin(math.radians(30)))  # positive elevation: it moves up
    assert up.near == pytest.approx(base.near + 1.0) and up.far == pytest.approx(base.far + 1.0)
    assert abs(float(np.dot(up.forward, up.true_up))) < 1e-12
    np.testing.assert_allclose(up.target, base.target)
    wide = orbit_camera(base.with_(convergence=2.0), Pose(0.0, 0.0, 4.0), keep_cone=True)
    assert wide.baseline == pytest.approx(2 * base.baseline) and wide.convergence == pytest.approx(4.0)


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        ("{bad", "bad JSON"),
        ("[1, 2]", "must be a JSON object"),
        ('{"azimuth": 3}', "missing field 'type'"),
        ('{"type": "zoom"}', "unknown message type"),
        ('{"type": "camera", "azimuth": NaN}', "not a number JSON allows"),
        ('{"type": "camera", "distance": Infinity}', "not a number JSON allows"),
        ('{"type": "camera", "elevation": 95}', "elevation must lie in"),
        ('{"type": "camera", "distance": -1}', "distance must lie in"),
        ('{"type": "camera", "azimuth": "left"}', "azimuth must be a number"),
        ('{"type": "camera", "azimuth": true}', "azimuth must be a number"),
        ('{"type": "tf"}', "exactly one of 'preset' or 'points'"),
        ('{"type": "tf", "preset": "nope"}', "unknown preset 'nope'"),
        ('{"type": "tf", "path": "/etc/passwd"}', "unknown field"),
        ('{"type": "tf", "points": [[0.5, 1, 1, 1, 1], [0.2, 0, 0, 0, 0]]}', "non-decreasing"),
        ('{"type": "tf", "points": [[0.0, 1, 1, 1, 1], [1.5, 0, 0, 0, 0]]}', "must lie in"),
        ('{"type": "tf", "points": [[0.0, 1, 1, 1, 2]]}', "must lie in"),
        ('{"type": "tf", "points": [[0.0, 1, 1]]}', r"must be \[x, r, g, b, a\]"),
        ('{"type": "settings", "layers": 9}', "layers must be an integer"),
        ('{"type": "settings", "references": 0}', "references must be"),
        ('{"type": "settings", "heuristic": "magic"}', "unknown heuristic"),
        ('{"type": "settings", "recast": 2}', "recast must be"),
        ('{"type": "settings", "format": "gif"}', "format must be"),
        ('{"type": "settings", "volume": "/tmp/x.npy"}', "unknown field"),
        ('{"type": "camera", "seq": -1}', "seq must be"),
        (b"\x00\x01", "binary messages"),
        ('{"type": "camera", "pad": "' + "x" * 20000 + '"}', "message too long"),
    ],
)
def test_parse_message_refuses_bad_input(payload, match):
    with pytest.raises(ProtocolError, match=match):
        parse_message(payload)


def test_parse_message_accepts_the_contract():
    m = parse_message('{"type": "camera", "azimuth": 190, "seq": 3}')
    assert m.camera == {"azimuth": -170.0} and m.seq == 3
    m = parse_message(json.dumps({"type": "tf", "points": [[0, 0, 0, 0, 0], [1, 1, 1, 1, 0.5]]}))
    assert m.tf.positions.tolist() == [0.0, 1.0]
    m = parse_message('{"type": "settings", "recast": "auto", "layers": 2, "references": 1, "quality": 70}')
    assert m.settings == {"recast": "auto", "layers": 2, "references": 1, "quality": 70}


# ------------------------------------------------------------------------------------ the app in process
def test_routes_page_health_stats_and_config(client):
    page = client.get("/")
    assert page.status_code == 200 and "/serve.js" in page.text and "/lfpick.js" in page.text
    assert "cdn" not in page.text.lower() and "https://" not in page.text
    assert "LFPick" in client.get("/lfpick.js").text and "lfServe" in client.get("/serve.js").text
    assert client.get("/healthz").json() == {"status": "ok"}
    stats = client.get("/stats").json()
    assert {"frames", "fps", "last"} <= set(stats)
    cfg = client.get("/config").json()
    assert (cfg["rows"], cfg["cols"], cfg["width"], cfg["height"]) == (3, 3, SIZE, SIZE)
    assert "grey_ramp" in cfg["presets"] and cfg["quilt"] == {"cols": 3, "rows": 3}


def test_each_message_type_gets_a_warp_frame_first_then_refined_and_exact(client, scene):
    with client.websocket_connect("/ws") as ws:
        first = [h["stage"] for h, _ in frames_until(ws, "exact")]
        assert first == ["warp", "refined", "exact"]
        for msg in ({"type": "camera", "azimuth": 15.0, "seq": 1}, {"type": "tf", "preset": "head_bone", "seq": 2},
                    {"type": "settings", "layers": 2, "seq": 3}):  # fmt: skip
            ws.send_json(msg)
            frames = frames_until(ws, "exact")
            assert [h["stage"] for h, _ in frames] == ["warp", "refined", "exact"], msg
            header, data = frames[0]
            assert header["seq"] == msg["seq"] and header["format"] == "png"
            assert (header["rows"], header["cols"], header["width"], header["height"]) == (3, 3, SIZE, SIZE)
            assert {"total", "encode", "warp", "render_reference"} <= set(header["ms"])
            assert views_of(header, data).shape == (9, SIZE, SIZE, 3)
            assert frames[1][0]["ms"]["render_reference"] == 0.0  # the refinement reuses the reference cast
        stats = client.get("/stats").json()
        assert stats["frames"]["warp"] >= 4 and {"encode", "send"} <= set(stats["last"])


def test_twenty_poses_at_once_give_at_most_three_warp_frames_the_last_one_exact(client, scene, monkeypatch):
    real_warp = scene.warp

    def warp(state):  # a frame as slow as a real one (the tiny scene warps in ~1 ms, faster than 20 sends)
        time.sleep(0.1)
        return real_warp(state)

    monkeypatch.setattr(scene, "warp", warp)
    with client.websocket_connect("/ws") as ws:
        frames_until(ws, "exact")
        ws.send_json({"type": "settings", "exact": False, "recast": 0})
        frames_until(ws, "warp")
        for i in range(20):
            ws.send_json({"type": "camera", "azimuth": 2.0 * i, "elevation": -i, "seq": 100 + i})
        warps = []
        while True:
            header, data = receive_frame(ws)
            warps.append((header, data))
            if header["seq"] == 119:
                break
        assert len(warps) <= 3
        header, data = warps[-1]
        assert header["camera"] == {"azimuth": 38.0, "elevation": -19.0, "distance": pytest.approx(1.9)}
        # the frame is the warp of exactly that pose
        state = scene.initial_state()
        pose = Pose(38.0, -19.0, state.pose.distance)
        expected = synthesise(scene.volume, scene.tf, scene.camera(pose), settings=scene.render_settings).lightfield
        np.testing.assert_array_equal(views_of(header, data), quantised(expected))


def test_exact_frame_equals_the_ray_cast_and_refined_equals_a_fresh_recast(client, scene):
    with client.websocket_connect("/ws") as ws:
        frames_until(ws, "exact")
        ws.send_json({"type": "camera", "azimuth": -25.0, "elevation": 10.0, "distance": 2.2})
        frames = {h["stage"]: (h, d) for h, d in frames_until(ws, "exact")}
    cam = scene.camera(Pose(-25.0, 10.0, 2.2))
    truth = render(scene.volume, scene.tf, cam, views="all", settings=scene.render_settings).rgb
    np.testing.assert_array_equal(views_of(*frames["exact"]), quantised(truth))
    fresh = synthesise(scene.volume, scene.tf, cam, settings=scene.render_settings, recast="auto").lightfield
    np.testing.assert_array_equal(views_of(*frames["refined"]), quantised(fresh))
    assert frames["refined"][0]["recast_fraction"] > 0
    # the exact stage cast only what the warp and refined frames had not: the reference view and the re-cast
    # pixels came from them (one of 9 views, plus the refined frame's share of the other 8)
    share = 1 / 9 + 8 / 9 * frames["refined"][0]["recast_fraction"]
    assert frames["exact"][0]["reused_fraction"] == pytest.approx(share, abs=1e-9)


def test_the_exact_frame_does_not_read_re_cast_pixels_from_the_shared_warp_buffer(scene, monkeypatch):
    """Another client's frame between the refined and the exact stage overwrites the warp buffer every client
    shares; the re-cast pixels the exact frame reuses were taken before (it is still the ray cast, pixel for
    pixel)."""
    from starlette.testclient import TestClient

    from lfnet.serve.app import create_app
    from lfnet.serve.session import Session

    original = Session._exact

    async def scribbled(self, *args, **kwargs):
        self.scene._buffer.fill_(0.5)  # what another client's warp frame would leave there
        return await original(self, *args, **kwargs)

    monkeypatch.setattr(Session, "_exact", scribbled)
    with TestClient(create_app(scene, refine_after_ms=20)) as c, c.websocket_connect("/ws") as ws:
        ws.send_json({"type": "settings", "recast": 0.2})
        frames = {}
        while "exact" not in frames or frames["exact"][0].get("reused_fraction", 0) <= 1 / 9:
            h, d = receive_frame(ws)
            frames[h["stage"]] = (h, d)
    assert frames["refined"][0]["recast_fraction"] > 0.1
    cam = scene.camera(scene.initial_state().pose)
    truth = render(scene.volume, scene.tf, cam, views="all", settings=scene.render_settings).rgb
    np.testing.assert_array_equal(views_of(*frames["exact"]), quantised(truth))


def test_bad_messages_get_one_line_errors_and_change_nothing(client):
    bad = ["{bad", '{"type": "zoom"}', '{"type": "camera", "azimuth": NaN}', '{"type": "camera", "elevation": 95}',
           '{"type": "camera", "azimuth": 10, "elevation": 95}', '{"type": "tf", "preset": "nope"}',
           '{"type": "tf", "points": [[0.5, 1, 1, 1, 1], [0.2, 0, 0, 0, 0]]}', '{"type": "settings", "layers": 0}',
           '{"azimuth": 1}']  # fmt: skip
    with client.websocket_connect("/ws") as ws:
        frames_until(ws, "exact")
        ws.send_json({"type": "settings", "exact": False, "recast": 0})
        ws.send_json({"type": "camera", "azimuth": 5.0, "seq": 1})
        while receive_frame(ws)[0]["seq"] != 1:
            pass
        for payload in [*bad, b"\x00binary"]:
            ws.send_bytes(payload) if isinstance(payload, bytes) else ws.send_text(payload)
            reply = ws.receive_json()
            assert reply["type"] == "error" and "\n" not in reply["message"] and reply["message"], payload
        ws.send_json({"type": "camera", "seq": 2})  # an empty pose: re-send the current one
        header, data = receive_frame(ws)
        assert header["seq"] == 2 and header["camera"]["azimuth"] == 5.0 and header["camera"]["elevation"] == 0.0
        assert header["stage"] == "warp" and views_of(header, data).shape[0] == 9


def test_two_clients_keep_their_own_state_and_a_leaving_one_disturbs_nobody(client):
    with client.websocket_connect("/ws") as a, client.websocket_connect("/ws") as b:
        a.send_json({"type": "camera", "azimuth": 20.0, "seq": 1})
        b.send_json({"type": "camera", "azimuth": -20.0, "seq": 1})
        ha = [h for h, _ in frames_until(a, "exact")]
        hb = [h for h, _ in frames_until(b, "exact")]
        while ha[-1]["seq"] != 1:
            ha = [h for h, _ in frames_until(a, "exact")]
        while hb[-1]["seq"] != 1:
            hb = [h for h, _ in frames_until(b, "exact")]
        assert ha[-1]["camera"]["azimuth"] == 20.0 and hb[-1]["camera"]["azimuth"] == -20.0
        with client.websocket_connect("/ws") as c:  # a third one leaves mid-frame
            c.send_json({"type": "camera", "azimuth": 70.0})
        b.send_json({"type": "camera", "elevation": 30.0, "seq": 2})
        frames = frames_until(b, "exact")
        assert frames[-1][0]["camera"] == {"azimuth": -20.0, "elevation": 30.0, "distance": pytest.approx(1.9)}
        assert client.get("/healthz").json() == {"status": "ok"}


def test_clients_past_the_bound_are_refused(scene):
    from starlette.testclient import TestClient

    from lfnet.serve.app import create_app

    with TestClient(create_app(scene, max_clients=1)) as c, c.websocket_connect("/ws") as first:
        with c.websocket_connect("/ws") as second:
            assert "too many clients" in second.receive_json()["message"]
        assert receive_frame(first)[0]["stage"] == "warp"


def test_a_tf_edit_reuses_the_volumes_brick_ranges(client, monkeypatch):
    prepare = sys.modules["lfnet.render.prepare"]  # the module (lfnet.render re-exports a function of that name)
    calls = []
    real = prepare.brick_ranges
    monkeypatch.setattr(prepare, "brick_ranges", lambda *a, **k: calls.append(1) or real(*a, **k))
    with client.websocket_connect("/ws") as ws:
        frames_until(ws, "exact")
        ws.send_json({"type": "tf", "points": [[0.0, 0, 0, 0, 0], [0.6, 1, 0.5, 0.2, 0.0], [1.0, 1, 1, 1, 0.8]]})
        frames_until(ws, "exact")
    assert calls == []  # the occupancy was rebuilt from the cached ranges, not from the voxels


def test_synthesis_reuses_a_reference_cast_only_when_it_holds_what_is_needed(scene):
    cam, kw = scene.base_camera, {"settings": scene.render_settings}
    # no front tracked (the prediction and the check track it)
    plain = synthesise(scene.volume, scene.tf, cam, predict=False, check_rays=0, **kw)
    with pytest.raises(ValueError, match=r"lacks the depth of \['first_hit'\]"):
        synthesise(scene.volume, scene.tf, cam, recast="auto", reference=plain.reference_render, **kw)
    with pytest.raises(ValueError, match="has no layers"):
        synthesise(
            scene.volume, scene.tf, cam, layers=2, reference=plain.reference_render, predict=False, check_rays=0, **kw
        )
    tracked = synthesise(scene.volume, scene.tf, cam, track_front=True, split_timing=False, **kw)
    torch.testing.assert_close(tracked.lightfield, plain.lightfield, rtol=0, atol=0)  # tracking changes no pixel
    reused = synthesise(scene.volume, scene.tf, cam, recast="auto", reference=tracked.reference_render, **kw)
    fresh = synthesise(scene.volume, scene.tf, cam, recast="auto", **kw)
    torch.testing.assert_close(reused.lightfield, fresh.lightfield, rtol=0, atol=0)
    assert reused.timings["render_reference"] == 0.0 and reused.reference_render is tracked.reference_render


def test_scene_over_the_pixel_bound_is_refused():
    with pytest.raises(ValueError, match="over max_pixels=100"):
        tiny_scene(max_pixels=100)


# ------------------------------------------------------------------------------------ the command
def test_default_bind_is_loopback_and_others_warn():
    from lfnet.config.hydra import compose
    from lfnet.serve.run import check_host

    cfg = compose("serve")
    assert cfg.host == "127.0.0.1" and check_host(cfg.host) is None and check_host("localhost") is None
    assert "warning" in check_host("0.0.0.0") and "no authentication" in check_host("192.0.2.1")


def _start_server(*args: str, timeout: float = 120.0):
    from lfnet.serve.run import launch

    try:
        return launch(args, timeout=timeout, stderr=subprocess.PIPE)
    except RuntimeError as exc:
        pytest.fail(str(exc))


def test_real_uvicorn_at_port_0_prints_its_address_and_answers(tmp_path):
    import httpx2 as httpx

    proc, url = _start_server("warmup=false", "volume.shape=[16,16,16]", "camera.width=16", "camera.height=16",
                              f"hydra.run.dir={tmp_path}")  # fmt: skip
    try:
        assert url.startswith("http://127.0.0.1:") and url.endswith("/") and not url.endswith(":0/")
        assert httpx.get(url + "healthz", timeout=10).json() == {"status": "ok"}
        assert "lfServe" in httpx.get(url + "serve.js", timeout=10).text
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_serve_refuses_bad_config_in_one_line():
    proc = subprocess.run([sys.executable, "-m", "lfnet.cli.serve", "layers=12", "warmup=false"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2 and proc.stderr.strip().startswith("error: layers must be an integer")


# ------------------------------------------------------------------------------------ the page in Chromium
@pytest.mark.slow
def test_page_in_headless_chromium_drag_brings_a_new_frame(tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains

    from .browser import chromium, wait_for

    proc, url = _start_server("volume.shape=[32,32,32]", "camera.width=64", "camera.height=64", "camera.rows=4",
                              "camera.cols=4", f"hydra.run.dir={tmp_path}", timeout=300)  # fmt: skip
    try:
        with chromium(screenshot_on_failure=tmp_path / "serve-page.png") as drv:
            drv.get(url)

            def wait(cond: str):
                return wait_for(drv, cond, 120.0)

            wait("return document.body.dataset.stage === 'exact'")
            status = drv.find_element("id", "status")
            before = status.text
            assert before.startswith("exact · ")
            n = drv.execute_script("return window.lfServe.frames.length")
            canvas = drv.find_element("id", "lf")
            ActionChains(drv).move_to_element(canvas).click_and_hold().move_by_offset(30, 10).release().perform()
            # the drag's last pose (−0.4°/px across, +0.4°/px down) is answered by a reference frame first (the
            # page warps it: WebGL2 in software here; tests/test_client_warp.py has the rest)
            wait(
                f"return window.lfServe.frames.slice({n}).some(f => f.stage === 'reference' && "
                "Math.abs(f.camera.azimuth + 12) < 1e-9 && Math.abs(f.camera.elevation - 4) < 1e-9)"
            )
            assert status.text != before
            wait("return document.body.dataset.stage === 'exact'")
            # the pointer's position picks the view: the top-left cell is view 0
            w, h = drv.execute_script(
                "const r = document.getElementById('lf').getBoundingClientRect(); return [r.width, r.height]"
            )  # the picture fills the window now
            assert w > 64 and h > 64
            ActionChains(drv).move_to_element_with_offset(canvas, -w / 2 + 3, -h / 2 + 3).perform()
            assert drv.execute_script("return window.lfServe.view") == 0 and "view 0 (row 0, col 0)" in status.text
            # quilt mode paints the whole quilt (4 × 4 tiles of 64²), fitted to the window with its aspect
            drv.find_element("id", "quilt").click()
            size = wait(
                "const c = document.getElementById('lf'), r = c.getBoundingClientRect(); "
                "return c.width === 256 && [c.width, c.height, r.left, r.top, r.right, r.bottom]"
            )
            win = drv.execute_script("return [window.innerWidth, window.innerHeight]")
            assert size[:2] == [256, 256] and size[2] >= 0 and size[3] >= 0
            assert size[4] <= win[0] + 0.5 and size[5] <= win[1] + 0.5
            assert max(size[4] - size[2], size[5] - size[3]) >= min(win) - 1
            assert drv.execute_script("return window.lfServe.errors.length") == 0
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_several_references_serve_every_stage():
    """``references`` 2 and auto go through the protocol to the synthesis; the refined frame casts them again."""
    m = parse_message('{"type": "settings", "references": "auto"}')
    assert m.settings == {"references": "auto"}
    scene = tiny_scene()
    state = replace(scene.initial_state(), settings=replace(scene.settings, references=2))
    warped = scene.warp(state)
    assert len(warped.reference_views) == 2
    refined = scene.refine(state, warped)
    assert len(refined.reference_views) == 2 and refined.recast_fraction > 0


def test_the_refined_frame_carries_the_check_and_the_drag_path_nothing_optional(client):
    """The refined frame carries the prediction and the check (its interval around its estimate); the warp frame,
    on the drag path, neither (DESIGN §8); the exact frame says it is exact."""
    with client.websocket_connect("/ws") as ws:
        frames = [h for h, _ in frames_until(ws, "exact")]
    by_stage = {h["stage"]: h for h in frames}
    p = by_stage["refined"]["predicted"]
    assert 0 < p["psnr"] <= 60 and p["calibration"] and len(p["per_view"]) == 9
    c = by_stage["refined"]["check"]
    assert c["method"] == "sampled" and c["low"] <= c["psnr"] <= c["high"] and 0 < c["rays"] <= 4096
    assert "per_view" not in c
    assert "predicted" not in by_stage["warp"] and "check" not in by_stage["warp"]
    assert by_stage["exact"]["predicted"] == {"psnr": None, "exact": True}
    assert by_stage["exact"]["check"]["method"] == "exact"


def test_a_stage_budget_runs_the_planner_once_per_tf(client, scene, monkeypatch):
    import lfnet.serve.scene as live

    calls = []
    real = live.plan_synthesis
    monkeypatch.setattr(live, "plan_synthesis", lambda *a, **k: calls.append(1) or real(*a, **k))
    with client.websocket_connect("/ws") as ws:
        frames_until(ws, "exact")
        ws.send_json({"type": "settings", "refined_budget_ms": 5000, "warp_budget_ms": 2000})
        frames = dict((h["stage"], h) for h, _ in frames_until(ws, "exact"))
        assert frames["refined"]["plan"]["target"] == {"budget_ms": 5000.0}
        assert frames["warp"]["plan"]["target"] == {"budget_ms": 2000.0}
        assert set(frames["refined"]["plan"]["chosen"]) >= {"references", "layers", "recast"}
        n = len(calls)
        ws.send_json({"type": "camera", "azimuth": 3.0})  # a new pose, the same TF and settings: no new plan
        frames_until(ws, "exact")
    assert n == 2 and len(calls) == 2


def test_the_warm_up_runs_every_stage_small_and_leaves_the_scene_as_it_was(scene):
    from lfnet.serve.run import WARMUP_SIZE, warm_up

    cam = scene.base_camera
    assert warm_up(scene) > 0
    assert scene.base_camera is cam and (cam.width, cam.height) != (WARMUP_SIZE, WARMUP_SIZE)
    res = scene.warp(scene.initial_state())
    assert res.lightfield.shape[-2:] == (cam.height, cam.width)
