"""The ``/ws`` messages of ``lfnet-serve`` (DESIGN §6), parsed and checked before anything changes.

A client sends one JSON object a message:

- ``{"type": "camera", "azimuth": DEG, "elevation": DEG, "distance": D}`` — any subset of the three (an
  empty one re-sends the current pose);
- ``{"type": "tf", "preset": NAME}`` or ``{"type": "tf", "points": [[x, r, g, b, a], ...]}``;
- ``{"type": "settings", ...}`` — any of :data:`SETTINGS`.

Every message may carry ``"seq"``, a non-negative integer the client picks; the frames answering it echo the
latest one (the page measures its latency with it). :func:`parse_message` either returns a checked
:class:`Message` or raises :class:`ProtocolError` with the one line the server sends back as
``{"type": "error", "message": ...}``; nothing is applied before the whole message has passed. No field names a
file: a client can never make the server open one.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

from lfnet.render import HEURISTICS
from lfnet.transfer import TransferFunction

__all__ = [
    "LIMITS",
    "MAX_DRAG_STEP",
    "SETTINGS",
    "Limits",
    "Message",
    "ProtocolError",
    "Settings",
    "parse_message",
    "parse_settings",
]


class ProtocolError(ValueError):
    """A message the server refuses; ``str(err)`` is the one-line reply."""


@dataclass(frozen=True)
class Limits:
    """The bounds every message is checked against."""

    max_message_bytes: int = 16384
    max_tf_points: int = 256
    azimuth: tuple[float, float] = (-1e6, 1e6)  # wrapped to [-180, 180) after parsing
    elevation: tuple[float, float] = (-89.0, 89.0)
    distance: tuple[float, float] = (0.2, 50.0)


LIMITS = Limits()


@dataclass(frozen=True)
class Settings:
    """What a client may change besides the camera and the TF.

    Attributes:
        recast: what the ``refined`` frame re-casts: ``"auto"`` (every unreliable pixel), a fraction in (0, 1],
            or ``0`` (no refined frame).
        layers: depth layers per reference ray, 1–8 (every stage).
        references: reference views ray-cast and blended: 1–16 or ``"auto"`` (every stage;
            :mod:`lfnet.synthesis.references`).
        heuristic: the depth heuristic.
        quality: JPEG quality, 1–100.
        format: ``"jpeg"`` (fast) or ``"png"`` (lossless).
        exact: send the ``exact`` frame (every view ray-cast) once the user holds still.
        warp: ``"client"`` (the page warps: interactive frames are ``reference`` frames, the reference view(s)
            with their disparity; :mod:`lfnet.serve.reference_frame`) or ``"server"`` (interactive frames are
            ``warp`` quilts, warped here). The page asks for ``"client"`` when it has WebGL2.
        drag_step: the marcher's step, in voxels, of the reference cast answering input that keeps coming (a
            drag): a cheaper cast at once, the full-quality one (``render.step``) once the user holds still for
            ``refine_after_ms``; ``0`` casts at full quality every time. Client warp only.
        drag_scale: the resolution of that cheaper cast, a fraction of the view's width and height in
            [0.125, 1] (the page shows it scaled up to the picture; 1: full resolution).
        warp_budget_ms: the ``warp`` frame's time budget (server warp): the planner
            (:mod:`lfnet.synthesis.planner`) picks references, layers and re-casting for it, once per TF and
            settings; ``None``: the settings as given.
        refined_budget_ms: the same for the ``refined`` frame (instead of ``recast``'s fixed rule).
    """

    recast: float | str = "auto"
    layers: int = 1
    references: int | str = 1
    heuristic: str = "two_layer"
    quality: int = 85
    format: str = "jpeg"
    exact: bool = True
    warp: str = "server"
    drag_step: float = 1.0
    drag_scale: float = 0.5
    warp_budget_ms: float | None = None
    refined_budget_ms: float | None = None


#: the largest ``drag_step`` (voxels) a client may ask for
MAX_DRAG_STEP = 8.0
#: the most reference views a client may ask for (each is a ray cast per frame)
MAX_REFERENCES = 16

#: the keys of a ``settings`` message
SETTINGS = (
    "recast",
    "layers",
    "references",
    "heuristic",
    "quality",
    "format",
    "exact",
    "warp",
    "drag_step",
    "drag_scale",
    "warp_budget_ms",
    "refined_budget_ms",
)
#: the largest stage budget a client may ask for (ms)
MAX_BUDGET_MS = 60000.0


@dataclass(frozen=True)
class Message:
    """A checked message: ``kind`` is ``"camera"``, ``"tf"`` or ``"settings"``.

    Attributes:
        camera: the pose fields the message sets (``azimuth``, ``elevation``, ``distance``).
        tf: the new transfer function (``tf`` messages).
        settings: the settings the message sets (already checked).
        seq: the client's sequence number, or ``None``.
    """

    kind: str
    camera: dict[str, float] = field(default_factory=dict)
    tf: TransferFunction | None = None
    settings: dict[str, object] = field(default_factory=dict)
    seq: int | None = None


def _reject_constant(name: str):
    raise ProtocolError(f"{name} is not a number JSON allows")


def _number(msg: dict, key: str, lo: float, hi: float) -> float:
    v = msg[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ProtocolError(f"{key} must be a number; got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v) or not (lo <= v <= hi):
        raise ProtocolError(f"{key} must lie in [{lo:g}, {hi:g}]; got {v!r}")
    return v


def _allowed(msg: dict, keys: tuple[str, ...], kind: str) -> None:
    unknown = sorted(set(msg) - {"type", "seq", *keys})
    if unknown:
        raise ProtocolError(f"unknown field(s) {unknown} in a {kind} message; known: {', '.join(keys)}")


def _camera(msg: dict, limits: Limits) -> dict[str, float]:
    keys = ("azimuth", "elevation", "distance")
    _allowed(msg, keys, "camera")
    pose = {k: _number(msg, k, *getattr(limits, k)) for k in keys if k in msg}
    if "azimuth" in pose:
        pose["azimuth"] = (pose["azimuth"] + 180.0) % 360.0 - 180.0
    return pose


def _tf(msg: dict, limits: Limits) -> TransferFunction:
    _allowed(msg, ("preset", "points"), "tf")
    if ("preset" in msg) == ("points" in msg):
        raise ProtocolError("a tf message needs exactly one of 'preset' or 'points'")
    if "preset" in msg:
        name = msg["preset"]
        if not isinstance(name, str) or name not in TransferFunction.presets():
            raise ProtocolError(f"unknown preset {name!r}; known: {', '.join(TransferFunction.presets())}")
        return TransferFunction.preset(name)
    pts = msg["points"]
    if not isinstance(pts, list) or not (1 <= len(pts) <= limits.max_tf_points):
        raise ProtocolError(f"points must be a list of 1 to {limits.max_tf_points} [x, r, g, b, a] entries")
    rows = []
    for i, p in enumerate(pts):
        if not isinstance(p, list) or len(p) != 5:
            raise ProtocolError(f"points[{i}] must be [x, r, g, b, a]; got {p!r}"[:200])
        if any(isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) for v in p):
            raise ProtocolError(f"points[{i}] must hold five finite numbers")
        rows.append([float(v) for v in p])
    try:
        return TransferFunction.from_points([r[0] for r in rows], [r[1:] for r in rows], name="custom")
    except ValueError as exc:  # unsorted or out-of-range points: the TF's own message
        raise ProtocolError(f"bad tf points: {exc}") from None


def parse_settings(msg: dict) -> dict[str, object]:
    """The checked values of the :data:`SETTINGS` keys in ``msg`` (others: :class:`ProtocolError`)."""
    _allowed(msg, SETTINGS, "settings")
    out: dict[str, object] = {}
    if "recast" in msg:
        v = msg["recast"]
        if v == "auto":
            out["recast"] = "auto"
        elif isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and 0 <= v <= 1:
            out["recast"] = float(v)
        else:
            raise ProtocolError(f"recast must be 'auto' or a fraction in [0, 1]; got {v!r}")
    if msg.get("references") == "auto":
        out["references"] = "auto"
    for key, lo, hi in (("layers", 1, 8), ("quality", 1, 100), ("references", 1, MAX_REFERENCES)):
        if key in msg and key not in out:
            v = msg[key]
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                extra = " or 'auto'" if key == "references" else ""
                raise ProtocolError(f"{key} must be an integer in [{lo}, {hi}]{extra}; got {v!r}")
            out[key] = v
    if "heuristic" in msg:
        if msg["heuristic"] not in HEURISTICS:
            raise ProtocolError(f"unknown heuristic {msg['heuristic']!r}; known: {', '.join(HEURISTICS)}")
        out["heuristic"] = msg["heuristic"]
    if "format" in msg:
        if msg["format"] not in ("jpeg", "png"):
            raise ProtocolError(f"format must be 'jpeg' or 'png'; got {msg['format']!r}")
        out["format"] = msg["format"]
    if "exact" in msg:
        if not isinstance(msg["exact"], bool):
            raise ProtocolError(f"exact must be true or false; got {msg['exact']!r}")
        out["exact"] = msg["exact"]
    if "warp" in msg:
        if msg["warp"] not in ("client", "server"):
            raise ProtocolError(f"warp must be 'client' or 'server'; got {msg['warp']!r}"[:300])
        out["warp"] = msg["warp"]
    if "drag_step" in msg:
        v = msg["drag_step"]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not 0 <= v <= MAX_DRAG_STEP:
            raise ProtocolError(f"drag_step must be a number of voxels in [0, {MAX_DRAG_STEP:g}]; got {v!r}"[:300])
        out["drag_step"] = float(v)
    if "drag_scale" in msg:
        v = msg["drag_scale"]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not 0.125 <= v <= 1:
            raise ProtocolError(f"drag_scale must be a fraction in [0.125, 1]; got {v!r}"[:300])
        out["drag_scale"] = float(v)
    for key in ("warp_budget_ms", "refined_budget_ms"):
        if key in msg:
            v = msg[key]
            ok = v is None or (not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
                               and 1 <= v <= MAX_BUDGET_MS)  # fmt: skip
            if not ok:
                raise ProtocolError(f"{key} must be null or a number of ms in [1, {MAX_BUDGET_MS:g}]; got {v!r}"[:300])
            out[key] = None if v is None else float(v)
    return out


def parse_message(data: str | bytes | None, limits: Limits = LIMITS) -> Message:
    """Parse and check one client message (see the module docstring).

    Raises:
        ProtocolError: for a binary message, one over :attr:`Limits.max_message_bytes`, bad JSON (``NaN`` and
            ``Infinity`` included), a non-object, an unknown type, a missing or unknown field, a number that is
            not finite or out of range, an unknown preset or heuristic, or TF points that are unsorted or outside
            [0, 1].
    """
    if not isinstance(data, str):
        raise ProtocolError("binary messages are not accepted: send JSON text")
    if len(data.encode("utf-8", "surrogatepass")) > limits.max_message_bytes:
        raise ProtocolError(f"message too long: at most {limits.max_message_bytes} bytes")
    try:
        msg = json.loads(data, parse_constant=_reject_constant)
    except ProtocolError:
        raise
    except (ValueError, RecursionError) as exc:
        raise ProtocolError(f"bad JSON: {exc}") from None
    if not isinstance(msg, dict):
        raise ProtocolError(f"a message must be a JSON object; got {type(msg).__name__}")
    if "type" not in msg:
        raise ProtocolError("missing field 'type' (camera, tf or settings)")
    seq = msg.get("seq")
    if seq is not None and (isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 2**53):
        raise ProtocolError(f"seq must be a non-negative integer; got {seq!r}")
    kind = msg["type"]
    if kind == "camera":
        return Message("camera", camera=_camera(msg, limits), seq=seq)
    if kind == "tf":
        return Message("tf", tf=_tf(msg, limits), seq=seq)
    if kind == "settings":
        return Message("settings", settings=parse_settings(msg), seq=seq)
    raise ProtocolError(f"unknown message type {kind!r}; known: camera, tf, settings"[:300])
