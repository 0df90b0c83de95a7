"""``lfnet-serve`` on an OME-Zarr pyramid as one websocket client sees it (issue #37, part 5): the first frame, and
how soon a view held still reaches its full level.

:func:`probe` starts ``lfnet-serve port=0 volume.path=PYRAMID`` in a fresh process (:func:`lfnet.serve.run.launch`),
connects one client in client-warp mode (``/ws?warp=client``, as the page does) and times, from outside:

- ``first_frame_s``: from the server's start (before its process is spawned) to the first frame received whole
  (its header and every payload): the initial pose's drag reference, cast from the coarse level;
- ``first_still_s``: from the server's start to the initial pose's first *still* frame (the first of its frames
  that is not a drag reference: the full reference, cast from the finer level of the region in view, or the
  refined frame when no full reference is needed);
- for each camera message of ``moves`` (e.g. a 20° azimuth turn, then a zoom via ``distance``), sent once the
  previous pose's still frame has arrived: ``still_s``, from sending it to its still frame received whole (issue
  #37's "a still view at its full level ≤ 3 s after the last input"), and, with ``exact=True``, ``exact_s`` to its
  exact frame.

Each frame's ``"level"`` and ``"region"`` (DESIGN §8 "Serve": the level, and the region of that level, the frame was
cast from) are kept: ``drag_level`` (the coarse level of the first frame) and each pose's ``still_level``.
``peak_bytes`` is the server process's peak resident memory (``VmHWM``), read before it is stopped.

Convention: a frame of a state is matched by its ``seq`` (the client's message counter, echoed in every frame
header); the initial state's frames carry ``seq: null``.
"""

from __future__ import annotations

import json
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["probe", "read_frame"]


def read_frame(ws, timeout: float) -> tuple[dict, float]:
    """The next frame's header (``progress`` messages skipped), its payloads read too; ``(header, perf_counter when
    its last byte arrived)``.

    Raises:
        RuntimeError: on an ``error`` message from the server.
        TimeoutError: when nothing arrives within ``timeout`` seconds.
    """
    deadline = time.perf_counter() + timeout
    while True:
        header = json.loads(ws.recv(timeout=max(0.01, deadline - time.perf_counter())))
        if header.get("type") == "progress":
            continue
        if header.get("type") != "frame":
            raise RuntimeError(f"lfnet-serve: {header}")
        # a reference frame: one binary message per payload; every other frame: one quilt
        for _ in range(len(header["payloads"]) if header["stage"] == "reference" else 1):
            ws.recv(timeout=max(0.01, deadline - time.perf_counter()))
        return header, time.perf_counter()


def _is_drag(header: dict) -> bool:
    return header["stage"] == "reference" and (header.get("lod") or {}).get("level") == "drag"


def _summary(header: dict, t: float, since: float) -> dict:
    return {"stage": "drag" if _is_drag(header) else header["stage"], "level": header.get("level"),
            "region": header.get("region"), "s": t - since}  # fmt: skip


def _peak_rss(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _until(ws, seq, since: float, timeout: float, stop) -> list[dict]:
    """Frames of ``seq`` (others skipped) until ``stop(summary)`` holds, each summarised with its time since
    ``since``."""
    deadline = time.perf_counter() + timeout
    got = []
    while True:
        header, t = read_frame(ws, deadline - time.perf_counter())
        if header.get("seq") != seq:
            continue
        got.append(_summary(header, t, since))
        if stop(got[-1]):
            return got


def probe(pyramid: str | Path, overrides: Sequence[str] = (), moves: Sequence[dict] = ({"azimuth": 20.0},),
          exact: bool = False, timeout: float = 300.0) -> dict:  # fmt: skip
    """Time ``lfnet-serve`` on ``pyramid`` (module docstring).

    Args:
        pyramid: the OME-Zarr folder (``volume.path``).
        overrides: more ``lfnet-serve`` overrides (e.g. the camera's size).
        moves: the camera messages, one pose each (``azimuth``/``elevation``/``distance``), sent in turn.
        exact: also wait for each pose's exact frame (``exact_s``); else the next message goes out at its still frame.
        timeout: seconds any one wait may take.

    Returns:
        ``{"startup_s", "first_frame_s", "first_still_s", "drag_level", "first_still_level", "first_frames",
        "moves": [{"message", "still_s", "still_level", "still_region", "exact_s", "frames"}], "peak_bytes"}``.
    """
    from websockets.sync.client import connect

    from lfnet.serve.run import launch

    with tempfile.TemporaryDirectory(prefix="lfnet-serve-probe-") as tmp:
        # a file, not a pipe (a pipe nobody reads could fill and stall the server); closed below
        err = open(Path(tmp) / "stderr.txt", "w+")
        t0 = time.perf_counter()
        try:
            proc, url = launch([f"hydra.run.dir={tmp}", f"volume.path={pyramid}", *overrides], timeout=timeout,
                               stderr=err)  # fmt: skip
        except RuntimeError as exc:
            err.seek(0)
            raise RuntimeError(f"{exc}: {err.read()[-1500:]}") from None
        startup = time.perf_counter() - t0
        try:
            with connect(url.replace("http://", "ws://") + "ws?warp=client", max_size=1 << 28,
                         open_timeout=60) as ws:  # fmt: skip
                first = _until(ws, None, t0, timeout, lambda f: True)
                first += _until(ws, None, t0, timeout, lambda f: f["stage"] != "drag")
                out = {"startup_s": startup, "first_frame_s": first[0]["s"], "drag_level": first[0]["level"],
                       "first_still_s": first[-1]["s"], "first_still_level": first[-1]["level"],
                       "first_still_region": first[-1]["region"], "first_frames": first, "moves": []}  # fmt: skip
                for seq, move in enumerate(moves, start=1):
                    ts = time.perf_counter()
                    ws.send(json.dumps({"type": "camera", **move, "seq": seq}))
                    frames = _until(ws, seq, ts, timeout, lambda f: f["stage"] != "drag")
                    still = frames[-1]
                    if exact:
                        frames += _until(ws, seq, ts, timeout, lambda f: f["stage"] == "exact")
                    out["moves"].append({"message": dict(move), "still_s": still["s"], "still_stage": still["stage"],
                                         "still_level": still["level"], "still_region": still["region"],
                                         "drag_level": frames[0]["level"],
                                         "exact_s": frames[-1]["s"] if exact else None, "frames": frames})  # fmt: skip
            out["peak_bytes"] = _peak_rss(proc.pid)
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            err.close()
    return out
