"""The ASGI app of ``lfnet-serve`` (Starlette): the page, its scripts, ``/healthz``, ``/stats`` and ``/ws``.

Routes (DESIGN §6):

- ``GET /`` the page; ``GET /serve.js``, ``/warp.js`` (the WebGL2 warp), ``/tf_editor.js`` and ``/lfpick.js``
  (the view picking shared with ``viewer.html``) its scripts; all read into memory when the app is made, so no
  request makes the server open a file;
- ``GET /healthz`` → ``{"status": "ok"}``;
- ``GET /stats`` → ``frames`` (counts by stage), ``fps`` (warp frames per second over the last 10 s), ``last``
  (the last frame's stage times in ms with ``encode`` and ``send``), ``median`` (per stage, last 100 frames);
- ``GET /config`` → what the page needs to start: grid, quilt layout, view size, initial pose and settings, the
  TF presets with their control points (for the opacity window) and the bounds;
- ``WS /ws`` → :class:`lfnet.serve.session.Session`, one per connection, at most ``max_clients`` at once; the
  query string may set the connection's first settings (``/ws?warp=client``: the page's first frame is then
  already a reference frame), checked as a ``settings`` message is.
"""

from __future__ import annotations

import asyncio
import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np
from starlette.applications import Starlette
from starlette.responses import JSONResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from lfnet.display.viewer import view_picking_script
from lfnet.transfer import TransferFunction

from .protocol import LIMITS, SETTINGS, Limits, ProtocolError, parse_settings
from .reference_frame import camera_dict, depth_model
from .scene import LiveScene
from .session import ServeStats, Session

__all__ = ["create_app"]

STATIC = Path(__file__).with_name("static")


def _presets() -> dict[str, list[list[float]]]:
    out = {}
    for name in TransferFunction.presets():
        tf = TransferFunction.preset(name)
        out[name] = [[float(x), *map(float, c)] for x, c in zip(tf.positions, tf.rgba)]
    return out


def page_config(scene: LiveScene, limits: Limits, refine_after_ms: float) -> dict:
    cam = scene.base_camera
    state = scene.initial_state()
    return {
        "rows": cam.rows,
        "cols": cam.cols,
        "width": cam.width,
        "height": cam.height,
        "ref": list(cam.reference_index),
        "quilt": {"cols": scene.layout[0], "rows": scene.layout[1]},
        "pose": state.pose.to_dict(),
        "settings": asdict(state.settings),
        "setting_keys": list(SETTINGS),
        "tf": state.tf.name,
        "presets": _presets(),
        "limits": {"elevation": list(limits.elevation), "distance": list(limits.distance)},
        "refine_after_ms": refine_after_ms,
        "camera": camera_dict(cam),
        "depth": depth_model(cam),
        "keep_cone": bool(scene.keep_cone),
        "background": [float(c) for c in scene.render_settings.background],
        "histogram": intensity_histogram(scene.volume),
    }


def intensity_histogram(volume, bins: int = 128, max_samples: int = 1 << 22) -> list[int]:
    """Counts of the volume's normalised intensities in ``bins`` equal bins of [0, 1] (the TF editor's backdrop),
    from a strided subsample of at most ~``max_samples`` voxels (a compact volume's level counts: no copy)."""
    if volume.compact:
        return [int(c) for c in volume.histogram(bins)]
    data = volume.data
    stride = max(1, round((data.numel() / max_samples) ** (1 / 3)))
    values = data[::stride, ::stride, ::stride].detach().cpu().numpy().reshape(-1)
    counts, _ = np.histogram(np.clip(values, 0.0, 1.0), bins=bins, range=(0.0, 1.0))
    return [int(c) for c in counts]


def query_settings(params) -> dict:
    """The settings a ``/ws`` query string sets (values as JSON where they parse, else as text), checked."""
    raw = {}
    for key, value in params.items():
        try:
            raw[key] = json.loads(value)
        except ValueError:
            raw[key] = value
    return parse_settings(raw)


def create_app(
    scene: LiveScene,
    *,
    refine_after_ms: float = 150.0,
    max_clients: int = 8,
    limits: Limits = LIMITS,
    executor: ThreadPoolExecutor | None = None,
) -> Starlette:
    """The app serving ``scene``; synthesis runs on ``executor`` (default: one thread, shared by all clients)."""
    executor = executor or ThreadPoolExecutor(max_workers=1, thread_name_prefix="lfnet-synthesis")
    stats = ServeStats()
    files = {
        "/": ((STATIC / "index.html").read_bytes(), "text/html; charset=utf-8"),
        "/serve.js": ((STATIC / "serve.js").read_bytes(), "text/javascript; charset=utf-8"),
        "/warp.js": ((STATIC / "warp.js").read_bytes(), "text/javascript; charset=utf-8"),
        "/tf_editor.js": ((STATIC / "tf_editor.js").read_bytes(), "text/javascript; charset=utf-8"),
        "/lfpick.js": (view_picking_script().encode("utf-8"), "text/javascript; charset=utf-8"),
    }
    config = page_config(scene, limits, refine_after_ms)

    async def static(request):
        body, media = files[request.url.path]
        return Response(body, media_type=media, headers={"Cache-Control": "no-cache"})

    async def healthz(request):
        return JSONResponse({"status": "ok"})

    async def stats_route(request):
        return JSONResponse(stats.to_dict())

    async def config_route(request):
        return JSONResponse(config)

    async def ws_route(websocket: WebSocket):
        await websocket.accept()
        if stats.clients >= max_clients:
            await websocket.send_json({"type": "error", "message": f"too many clients: at most {max_clients}"})
            await websocket.close(code=1013)
            return
        try:
            initial = query_settings(websocket.query_params)
        except ProtocolError as exc:
            await websocket.send_json({"type": "error", "message": str(exc)})
            await websocket.close(code=1008)
            return
        stats.clients += 1
        try:
            await Session(websocket, scene, executor, stats, refine_after_ms, limits, initial).run()
        except (WebSocketDisconnect, asyncio.CancelledError, RuntimeError, OSError):
            pass  # the client went away: its session ends, the others go on
        finally:
            stats.clients -= 1

    routes = [Route(path, static) for path in files]
    routes += [
        Route("/healthz", healthz),
        Route("/stats", stats_route),
        Route("/config", config_route),
        WebSocketRoute("/ws", ws_route),
    ]
    app = Starlette(routes=routes)
    app.state.stats, app.state.scene, app.state.executor = stats, scene, executor
    return app
