"""Benchmark of ``lfnet-serve`` (issue #18) as a user sees it: the server on the default head, Debian's headless
Chromium on its page, a 36-pose orbit.

For each run (the default 256² 8×8 grid, then ``display=lkg_portrait``) it starts ``lfnet-serve port=0``, opens
the page in Chromium (selenium, the system browser), waits for the first exact frame, then moves the camera
through ``--poses`` poses of an orbit at ``--rate`` Hz by calling the page's own input function
(``lfServe.setPose``, what the drag handler calls: it records the input time and sends the message). The page
records every painted frame. Recorded:

- ``fps_warp``: warp frames painted per second from the first input to the last orbit frame painted;
- ``latency_ms`` ``p50``/``p95``: input → frame painted, over the orbit's warp frames;
- ``refined_ms``, ``exact_ms``: from the last input to those frames of the last pose painted;
- ``stages_ms``: per-stage medians of the server's frames (``GET /stats``), ``encode`` and ``send`` included, and
  ``encode_send_share``: (encode + send) / (synthesis + encode + send) of a warp frame;
- ``psnr_warp``, ``psnr_refined``: the warp and refined frames of the last pose against its exact frame, taken
  losslessly (``format=png``) by a second client (means over the non-reference views).

    python scripts/bench_serve.py --out runs/bench_serve.json [--poses 36] [--rate 20] [--no-lkg]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lfnet.evaluation.provenance import environment  # noqa: E402
from lfnet.jsonio import write_json  # noqa: E402
from lfnet.metrics import lightfield_scores  # noqa: E402
from lfnet.serve.encode import decode_quilt  # noqa: E402
from lfnet.serve.run import launch  # noqa: E402
from tests.browser import chromium, missing_browser, wait_for  # noqa: E402

TARGETS = {"fps_warp": 10.0, "latency_p95_ms": 150.0, "refined_ms": 1000.0, "exact_ms": 5000.0,
           "encode_send_share": 0.25}  # fmt: skip


def start_server(overrides: list[str]):
    return launch(["hydra.run.dir=/tmp/lfnet-bench-serve", *overrides])


def orbit(url: str, poses: int, rate: float, window=(1400, 1000)) -> dict:
    with chromium(window) as drv:
        drv.get(url)
        wait_for(drv, "return document.body.dataset.stage === 'exact'", 600)
        t_first = drv.execute_script("return performance.now()")
        for i in range(poses):
            az = 360.0 * (i + 1) / poses
            el = 15.0 * math.sin(2 * math.pi * (i + 1) / poses)
            drv.execute_script(f"lfServe.setPose({{azimuth: {az - 360.0 if az > 180 else az}, elevation: {el}}})")
            time.sleep(1.0 / rate)
        t_last = drv.execute_script("return performance.now()")
        wait_for(drv, "const f = lfServe.frames; return f.length && f[f.length - 1].stage === 'exact' && "
                      "f[f.length - 1].seq === Math.max(...f.map(x => x.seq || 0))", 600)  # fmt: skip
        frames = drv.execute_script("return lfServe.frames")
    last = max(f["seq"] or 0 for f in frames)
    orbit_frames = [f for f in frames if f["stage"] == "warp" and f["seq"] and f["painted"] >= t_first]
    t_end = max(f["painted"] for f in orbit_frames)
    t_last_input = next(f["painted"] - f["latency"] for f in frames if f["seq"] == last and f["latency"] is not None)
    lat = [f["latency"] for f in orbit_frames if f["latency"] is not None]

    def after_last(stage):
        hit = [f for f in frames if f["seq"] == last and f["stage"] == stage]
        return hit[0]["painted"] - t_last_input if hit else None

    return {
        "poses": poses,
        "input_rate_hz": rate,
        "orbit_s": (t_last - t_first) / 1e3,
        "frames_painted": len(orbit_frames),
        "fps_warp": len(orbit_frames) / max((t_end - t_first) / 1e3, 1e-9),
        "latency_ms": {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)), "n": len(lat)},
        "refined_ms": after_last("refined"),
        "exact_ms": after_last("exact"),
    }


def stages(url: str) -> dict:
    import httpx2 as httpx

    stats = httpx.get(url + "stats", timeout=30).json()
    med = stats["median"]
    warp = med.get("warp", {})
    share = None
    if warp:
        share = (warp["encode"] + warp["send"]) / (warp["total"] + warp["encode"] + warp["send"])
    return {"stages_ms": med, "encode_send_share": share, "frames": stats["frames"]}


def quality(url: str, pose: dict) -> dict:
    """Warp and refined frames of ``pose`` against its exact frame, lossless, through a second client."""
    from websockets.sync.client import connect

    ws_url = url.replace("http://", "ws://") + "ws"
    got = {}
    with connect(ws_url, max_size=1 << 28, open_timeout=60) as ws:
        ws.send(json.dumps({"type": "settings", "format": "png", "seq": 1}))
        ws.send(json.dumps({"type": "camera", **pose, "seq": 2}))
        while "exact" not in got:
            header = json.loads(ws.recv(timeout=600))
            if header["type"] != "frame":
                raise RuntimeError(header)
            data = ws.recv(timeout=600)
            if header["seq"] == 2:
                q = header["quilt"]
                views = decode_quilt(data, (q["cols"], q["rows"]), (header["width"], header["height"]))
                got[header["stage"]] = torch.from_numpy(views).permute(0, 3, 1, 2).float() / 255.0
                ref = (header["rows"] // 2) * header["cols"] + header["cols"] // 2
    out = {}
    for stage in ("warp", "refined"):
        if stage in got:
            psnr = lightfield_scores(got[stage], got["exact"], ref)["psnr"]["mean"]
            out[f"psnr_{stage}"] = psnr if math.isfinite(psnr) else None
    return out


def run(name: str, overrides: list[str], args) -> dict:
    print(f"[{name}] starting lfnet-serve {' '.join(overrides)} ...", flush=True)
    proc, url = start_server(overrides)
    try:
        result = {"name": name, "overrides": overrides, **orbit(url, args.poses, args.rate)}
        result |= stages(url)
        result |= quality(url, {"azimuth": 40.0, "elevation": 10.0})
    finally:
        proc.terminate()
        proc.wait(timeout=60)
    met = {
        "fps_warp": result["fps_warp"] >= TARGETS["fps_warp"],
        "latency_p95_ms": result["latency_ms"]["p95"] <= TARGETS["latency_p95_ms"],
        "refined_ms": result["refined_ms"] is not None and result["refined_ms"] <= TARGETS["refined_ms"],
        "exact_ms": result["exact_ms"] is not None and result["exact_ms"] <= TARGETS["exact_ms"],
        "encode_send_share": result["encode_send_share"] is not None
        and result["encode_send_share"] <= TARGETS["encode_send_share"],
    }
    result["targets"] = {"values": TARGETS, "met": met}
    print(json.dumps({k: result[k] for k in ("fps_warp", "latency_ms", "refined_ms", "exact_ms",
                                            "encode_send_share", "psnr_warp", "psnr_refined")}, indent=1))  # fmt: skip
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_serve.json"))
    ap.add_argument("--poses", type=int, default=36)
    ap.add_argument("--rate", type=float, default=20.0, help="orbit inputs per second")
    ap.add_argument("--no-lkg", action="store_true", help="skip the display=lkg_portrait run")
    args = ap.parse_args()
    reason = missing_browser()
    if reason:
        sys.exit(f"error: {reason}")
    runs = [run("head_256_8x8", [], args)]
    if not args.no_lkg:
        runs.append(run("head_lkg_portrait", ["display=lkg_portrait"], args))
    out = {"environment": environment(torch.device("cpu")), "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, out, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
