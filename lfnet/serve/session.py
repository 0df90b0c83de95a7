"""One WebSocket client of ``lfnet-serve``: its own view state and the latest-wins progressive scheduler.

Two tasks per client share the state:

- the *receiver* parses each message (:func:`lfnet.serve.protocol.parse_message`); a bad one gets the one-line
  error reply and changes nothing; a good one replaces the state and bumps its version. Nothing queues: the
  newest state simply overwrites the one waiting, so at most one pose waits.
- the *worker* answers the newest state: a ``warp`` frame at once (with ``settings.warp == "client"``: a
  ``reference`` frame, the reference view(s) cast at the drag level of detail, which the page warps itself;
  :mod:`lfnet.serve.reference_frame`); then, after ``refine_after_ms`` without input, (client warp: the
  full-quality reference frame, then) a ``refined`` frame; then the ``exact`` frame, a chunk of rays per step (only
  the rays the earlier stages did not already cast exactly).
  Any new input abandons the rest (between chunks for the exact stage) and starts again.

On an OME-Zarr pyramid the first frame of a state (the drag-level reference, the warp) is cast from the coarse level
and the still frames from the finer level of the region in view (:meth:`LiveScene.volume_for`); each frame header
names the level (and the region) it was made from. The exact frame is cast from the volume of the same state's
refined frame (or full reference).

Synthesis runs on one worker thread that every client shares (two cores: frames are serialised, never
interleaved), so the event loop keeps answering ``/healthz`` and new input during a frame. A client that goes
away mid-frame only loses its own frame.
"""

from __future__ import annotations

import asyncio
import json
import statistics
import time
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, replace

import torch

from lfnet.render import LayerSettings

from .encode import encode_quilt
from .protocol import Limits, Message, ProtocolError, parse_message
from .reference_frame import reference_header
from .scene import LiveScene, Pose, ReferenceCast, ViewState

__all__ = ["ServeStats", "Session", "apply_message"]


def _pyramid_level(volume) -> dict:
    """``{"level": N}`` when the volume a frame was made from is a level of an OME-Zarr pyramid (DESIGN §8), with
    ``"region": [[z0, z1], [y0, y1], [x0, x1]]`` (that level's voxels) when it holds only part of the level; else
    nothing."""
    pyramid = getattr(volume, "meta", {}).get("pyramid")
    if not pyramid:
        return {}
    out = {"level": int(pyramid["level"])}
    region = pyramid.get("region")
    shape = pyramid.get("level_shapes", [None] * (out["level"] + 1))[out["level"]]
    if region is not None and shape is not None and [list(r) for r in region] != [[0, int(n)] for n in shape]:
        out["region"] = [[int(a), int(b)] for a, b in region]
    return out


class ServeStats:
    """What ``GET /stats`` reports: frames by stage, warp frames per second over the last 10 s, the last frame's
    stage times, and per-stage medians over the last 100 frames (``median``)."""

    def __init__(self) -> None:
        self.frames: Counter[str] = Counter()
        self._warp_times: deque[float] = deque(maxlen=1000)
        self.last: dict[str, float] = {}
        self.last_stage: str | None = None
        self._history: dict[str, deque[dict[str, float]]] = {}
        self.clients = 0

    def record(self, stage: str, ms: dict[str, float]) -> None:
        self.frames[stage] += 1
        if stage == "warp":
            self._warp_times.append(time.monotonic())
        self.last, self.last_stage = dict(ms), stage
        if stage == "reference":
            self._warp_times.append(time.monotonic())
        self._history.setdefault(stage, deque(maxlen=100)).append(dict(ms))

    def fps(self, window_s: float = 10.0) -> float:
        now = time.monotonic()
        return sum(1 for t in self._warp_times if now - t <= window_s) / window_s

    def to_dict(self) -> dict:
        median = {
            stage: {k: statistics.median(r[k] for r in rows if k in r) for k in sorted({k for r in rows for k in r})}
            for stage, rows in self._history.items()
        }
        return {"frames": dict(self.frames), "fps": self.fps(), "last": self.last, "last_stage": self.last_stage,
                "median": median, "clients": self.clients}  # fmt: skip


def apply_message(state: ViewState, msg: Message) -> ViewState:
    """The state after a checked message (a new object; ``state`` is unchanged)."""
    if msg.kind == "camera":
        return replace(state, pose=Pose(**{**state.pose.to_dict(), **msg.camera}))
    if msg.kind == "tf":
        return replace(state, tf=msg.tf)
    return replace(state, settings=replace(state.settings, **msg.settings))


@dataclass
class _Frame:
    stage: str
    header: dict
    data: list[bytes]


class Session:
    """One client (module docstring).

    Args:
        websocket: an accepted Starlette WebSocket.
        scene: the shared scene.
        executor: the one-thread executor every client's synthesis runs on.
        stats: the server's counters.
        refine_after_ms: quiet time before the refined frame.
        limits: the message bounds.
        initial: checked settings that replace the scene's for this client (the ``/ws`` query string).
    """

    def __init__(self, websocket, scene: LiveScene, executor: Executor, stats: ServeStats,
                 refine_after_ms: float = 150.0, limits: Limits | None = None,
                 initial: dict | None = None) -> None:  # fmt: skip
        self.ws, self.scene, self.executor, self.stats = websocket, scene, executor, stats
        self.refine_after = max(0.0, float(refine_after_ms)) / 1e3
        self.limits = limits or Limits()
        self.state = scene.initial_state()
        if initial:
            self.state = replace(self.state, settings=replace(self.state.settings, **initial))
        self.version = 0
        self.seq: int | None = None
        self.frame_id = 0
        self._wake = asyncio.Event()
        self._send_lock = asyncio.Lock()

    # ------------------------------------------------------------------ I/O
    async def _send_json(self, obj: dict) -> None:
        async with self._send_lock:
            await self.ws.send_text(json.dumps(obj, allow_nan=False))

    async def _send_frame(self, frame: _Frame) -> None:
        t0 = time.perf_counter()
        async with self._send_lock:  # the header and its images go out together, never split by an error reply
            await self.ws.send_text(json.dumps(frame.header, allow_nan=False))
            for blob in frame.data:
                await self.ws.send_bytes(blob)
        ms = {**frame.header["ms"], "send": 1e3 * (time.perf_counter() - t0)}
        self.stats.record(frame.stage, ms)

    async def run(self) -> None:
        """Serve the client until it disconnects."""
        self._wake.set()  # the first frame: the initial state
        worker = asyncio.create_task(self._work())
        try:
            await self._receive()
        finally:
            worker.cancel()
            try:
                await worker
            except (asyncio.CancelledError, Exception):  # a worker that failed on a closed socket: nothing to do
                pass

    async def _receive(self) -> None:
        while True:
            message = await self.ws.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("text")
            if data is None:
                data = message.get("bytes")
            try:
                msg = parse_message(data, self.limits)
            except ProtocolError as exc:
                await self._send_json({"type": "error", "message": str(exc)})
                continue
            self.state = apply_message(self.state, msg)
            if msg.seq is not None:
                self.seq = msg.seq
            self.version += 1
            self._wake.set()

    # ------------------------------------------------------------------ the scheduler
    async def _job(self, fn: Callable[[], object]):
        return await asyncio.get_running_loop().run_in_executor(self.executor, fn)

    def _stale(self, version: int) -> bool:
        return self.version != version

    async def _quiet_for(self, seconds: float) -> bool:
        """True when no input arrives within ``seconds``."""
        try:
            await asyncio.wait_for(self._wake.wait(), timeout=seconds)
        except TimeoutError:
            return True
        return False

    async def _work(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            try:
                await self._answer(self.version, self.state, self.seq)
            except (asyncio.CancelledError, RuntimeError, OSError):
                raise  # cancelled, or the socket is gone
            except Exception as exc:  # a frame that failed: say so in one line, keep serving
                message = " ".join(f"frame failed: {type(exc).__name__}: {exc}".split())[:500]
                await self._send_json({"type": "error", "message": message})

    async def _answer(self, version: int, state: ViewState, seq: int | None) -> None:
        """The stages for one state, until they are done or new input makes them stale."""
        if state.settings.warp == "client":
            warped, frame = await self._job(lambda: self._reference_frame(state, seq, "drag"))
            await self._send_frame(frame)
            if self._stale(version) or not await self._quiet_for(self.refine_after):
                return
            coarse = self.scene.source is not None and not await self._job(lambda: self.scene.is_still(state, warped))
            if warped.lod["level"] != "full" or coarse:
                # the user holds still: the full-quality reference first (on a pyramid: of the finer level)
                warped, frame = await self._job(lambda: self._reference_frame(state, seq, "full"))
                if self._stale(version):
                    return
                await self._send_frame(frame)
        else:
            warped, frame = await self._job(lambda: self._warp_frame(state, seq))
            await self._send_frame(frame)
            if self._stale(version) or not await self._quiet_for(self.refine_after):
                return
        known = None
        if state.settings.recast:
            _, frame, known = await self._job(lambda: self._refined_frame(state, seq, warped))
            if self._stale(version):
                return
            await self._send_frame(frame)
        if state.settings.exact:
            if known is None:  # the volume of this state's full reference (client warp): the exact frame renders it
                volume = warped.volume if state.settings.warp == "client" else None
                known = await self._job(lambda: self._known(state, volume, warped))
            await self._exact(state, seq, version, known)

    def _known(self, state: ViewState, volume, *earlier, fresh=None) -> tuple:
        """``(volume, flat, rgb)``: the exact stage's volume (``None``: the still stage's) and the rays ``earlier``
        cast exactly from it (:meth:`LiveScene.known_exact`; re-cast pixels from ``fresh`` only, the synthesis of
        this job)."""
        volume = self.scene.volume_for(state, "still") if volume is None else volume
        return (volume, *self.scene.known_exact(state, *earlier, volume=volume, fresh=fresh))

    async def _exact(self, state: ViewState, seq: int | None, version: int, known) -> None:
        """The exact frame of ``volume``: the rays the earlier stages of this state did not cast exactly from it,
        cast a chunk at a time. ``known = (volume, flat, rgb)``: that volume and the rays already cast
        (:meth:`LiveScene.known_exact`), taken in the same job as the synthesis that cast them (a re-cast pixel lives
        in the warp buffer every client shares, which the next client's frame overwrites)."""
        volume, flat, rgb = known
        cam = self.scene.camera(state.pose)
        hw = cam.height * cam.width
        lf = torch.empty(cam.n_views, 3, hw)
        lf[flat // hw, :, flat % hw] = rgb
        render_ms = 0.0
        total = cam.n_views * hw
        done = reused = int(flat.numel())
        for chunk in self.scene.exact_chunks(state, flat):
            rgb, ms = await self._job(lambda chunk=chunk: self.scene.exact(state, chunk, volume))
            if self._stale(version):  # new input: abandon within one chunk
                return
            lf[chunk // hw, :, chunk % hw] = rgb
            render_ms += ms
            done += int(chunk.numel())
            if state.settings.warp == "client":  # the page shows the exact stage's progress
                await self._send_json({"type": "progress", "stage": "exact", "done": done, "total": total,
                                       "seq": seq})  # fmt: skip
        # every view ray-cast: nothing to predict or check
        exact = {"predicted": {"psnr": None, "exact": True}, "check": {"psnr": None, "method": "exact"},
                 "reused_fraction": reused / total}  # fmt: skip
        lf = lf.reshape(cam.n_views, 3, cam.height, cam.width)
        frame = await self._job(lambda: self._frame("exact", state, seq, lf, {"full_render": render_ms,
                                                                             "total": render_ms}, exact,
                                                    volume))  # fmt: skip
        if not self._stale(version):
            await self._send_frame(frame)

    # ------------------------------------------------------------------ frames (worker thread)
    def _frame(self, stage: str, state: ViewState, seq: int | None, lightfield: torch.Tensor, ms: dict,
               extra: dict | None = None, volume=None) -> _Frame:  # fmt: skip
        t0 = time.perf_counter()
        s = state.settings
        data = encode_quilt(lightfield, self.scene.layout, s.format, s.quality)
        ms = {**ms, "encode": 1e3 * (time.perf_counter() - t0)}
        cam = self.scene.base_camera
        self.frame_id += 1
        header = {"type": "frame", "id": self.frame_id, "stage": stage, "rows": cam.rows, "cols": cam.cols,
                  "width": cam.width, "height": cam.height, "format": s.format, "ms": ms,
                  "quilt": {"cols": self.scene.layout[0], "rows": self.scene.layout[1]},
                  "seq": seq, "camera": state.pose.to_dict(), "bytes": len(data), **(extra or {})}  # fmt: skip
        header |= _pyramid_level(self.scene.volume if volume is None else volume)
        return _Frame(stage, header, [data])

    def _reference_frame(self, state: ViewState, seq: int | None, lod: str) -> tuple[ReferenceCast, _Frame]:
        cast = self.scene.reference(state, lod)
        s = state.settings
        background = self.scene.render_settings.background
        header, blobs = reference_header(cast, refine_steps=self.scene.refine_steps, background=background,
                                         fmt=s.format, quality=s.quality, layer_warp=self.scene.layering.warp,
                                         merge=self.scene.splat_merge(cast.camera))  # fmt: skip
        self.frame_id += 1
        header |= {"id": self.frame_id, "seq": seq, "camera": state.pose.to_dict(),
                   "quilt": {"cols": self.scene.layout[0], "rows": self.scene.layout[1]}}  # fmt: skip
        header["ms"]["total"] = header["ms"]["render_reference"] + header["ms"]["disparity"]
        header["bytes"] = sum(len(b) for b in blobs)
        header |= _pyramid_level(cast.volume)
        return cast, _Frame("reference", header, blobs)

    def _warp_frame(self, state: ViewState, seq: int | None):
        res = self.scene.warp(state)
        return res, self._frame("warp", state, seq, res.lightfield, self.scene.stage_ms(res), _prediction(res),
                                res.volume)  # fmt: skip

    def _refined_frame(self, state: ViewState, seq: int | None, warped):
        """``(result, frame, known)``: the refined synthesis, its frame, and what it and ``warped`` cast exactly for
        the exact stage (``(volume, flat, rgb)``, taken now: the re-cast pixels are in the shared warp buffer)."""
        res = self.scene.refine(state, warped)
        extra = {"recast_fraction": res.recast_fraction, **_prediction(res)}
        frame = self._frame("refined", state, seq, res.lightfield, self.scene.stage_ms(res), extra, res.volume)
        return res, frame, self._known(state, res.volume, warped, res, fresh=res)


def _prediction(res) -> dict:
    """A frame header's ``references``, ``layers`` and ``layer_warp`` (what the light field was warped from and
    how), ``predicted`` and ``check`` (when measured) and, when planned, the plan's choice and why."""
    K = 1 if res.layers is None else int(res.layers.max_layers)
    layering = (res.settings.layering if res.settings is not None else None) or LayerSettings()
    out = {"references": len(res.reference_views), "layers": K, "layer_warp": layering.warp if K > 1 else None}
    if res.predicted is not None:
        out["predicted"] = res.predicted.to_dict()
    if res.check is not None:  # the check's number and interval (DESIGN §8), without its per-view lists
        out["check"] = {k: v for k, v in res.check.to_dict().items() if not k.startswith("per_view")}
    if res.plan is not None:
        out["plan"] = {"chosen": res.plan["chosen"], "why": res.plan["why"], "target": res.plan["target"]}
    return out
