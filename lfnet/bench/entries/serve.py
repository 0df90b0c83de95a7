"""``serve``: ``lfnet-serve`` as a user sees it (issues #18, #29): the server on the default head, Debian's headless
Chromium on its page, an orbit of ``--poses`` inputs at ``--rate`` Hz, in both modes side by side in one run:

- ``client``: the page warps (WebGL2; in headless Chromium that is SwiftShader, software on the same 2 cores as
  the server); interactive frames are reference frames, and every input is painted at once by re-projecting the
  last reference (the preview);
- ``server``: today's quilts (the page opened with ``?warp=server``), the server warps every view.

For each run (the default 256² 8×8 grid, then ``display=lkg_portrait``) and mode it starts ``lfnet-serve port=0``,
opens the page, waits for the first exact frame, then moves the camera through the orbit by calling the page's own
input function (``lfServe.setPose``, what the drag handler calls: it records the input time and sends the message).
The page records every paint. Recorded (DESIGN §7's ``runs``):

- ``fps_paint``: paints per second from the first input to the last orbit paint (client: previews and fresh
  references; server: warp quilts), ``fps_fresh``: fresh server frames painted per second over the same span;
- ``latency_ms``: ``preview`` and ``fresh`` ``p50``/``p95``, input → painted (client: the preview paint of that
  input, and the reference frame answering it; server: ``fresh`` is the warp frame, ``p95`` kept at the top
  level as before);
- ``bytes_per_frame``: the mean size of the interactive frames painted during the orbit;
- ``refined_ms``, ``exact_ms``: from the last input to those frames of the last pose painted;
- ``agreement_db``: client mode, once the last pose is still: the page's views (``readPixels``) against
  ``warp_light_field`` (or the layered warp) of the very reference the page holds (``tests/page_warp.py``);
- ``renderer``: WebGL's ``RENDERER`` string; ``stages_ms`` and ``encode_send_share`` from ``GET /stats``;
- ``view``: the view the page shows during the orbit (``view``, default 0: a corner of the grid, the largest
  shift; the page's first view, the reference, warps nothing);
- ``layers`` and ``layer_warp`` (issue #38): the layers asked for and the layered warp the page showed (``splat``
  or ``backward``; the server's in server mode); ``splat_agreement_db`` (client mode with layers): the page's views
  against the server's own splat of the last pose (``format=png``, through a second client);
- ``drag_path_ms`` (client mode): the medians over the orbit's fresh reference frames of their stages — ``cast``
  (the reference cast and its disparity), ``encode`` (the server's), ``wait_send`` (input to the last byte in the
  page, less cast and encode: the queue behind the previous frame and the transfer), ``decode`` (payloads to
  textures) and ``paint`` (the warp, its pixels done) — and the preview paints' ``preview_paint`` median and p95;
- ``psnr_warp``, ``psnr_refined`` (server mode): the warp and refined frames of a pose against its exact frame,
  losslessly (``format=png``) through a second client.

    python scripts/bench_serve.py --out runs/bench_serve.json [--poses 60] [--rate 20] [--no-lkg]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from lfnet.bench.markdown import cell, table
from lfnet.bench.record import figure, target
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.bench.scenes import checkout_helper, no_checkout
from lfnet.evaluation.provenance import environment
from lfnet.metrics import lightfield_scores
from lfnet.serve.encode import decode_quilt
from lfnet.serve.run import launch

#: issues #29 and #38's targets (client mode; server mode keeps issue #18's): the exact frame within 3 s of the last
#: input at 256² (10 s on lkg_portrait), the page's splat within 40 dB of the server's, no more bytes per frame than
#: issue #29's 10.6 kB at 256² with one layer
TARGETS = {"preview_p95_ms": 50.0, "fps_fresh_256": 15.0, "fps_fresh_lkg": 8.0, "bytes_share": 0.15,
           "agreement_db": 45.0, "refined_ms": 1000.0, "exact_ms_256": 3000.0, "exact_ms_lkg": 10000.0,
           "splat_agreement_db": 40.0, "bytes_per_frame_256": 10600.0}  # fmt: skip


ORBIT_JS = """
const [poses, rate, done] = arguments;
const t0 = performance.now();
let i = 0;
const timer = setInterval(function () {
  i += 1;
  let az = 360 * i / poses;
  if (az > 180) az -= 360;
  lfServe.setPose({azimuth: az, elevation: 15 * Math.sin(2 * Math.PI * i / poses)});
  if (i >= poses) { clearInterval(timer); done([t0, performance.now()]); }
}, 1000 / rate);
"""


def start_server(overrides: list[str]):
    return launch(["hydra.run.dir=/tmp/lfnet-bench-serve", *overrides])


def _pct(values, q):
    return float(np.percentile(values, q)) if values else None


def _median(values):
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def drag_path(fresh: list[dict], paints: list[dict]) -> dict:
    """The medians of the fresh reference frames' stages, input to paint (module docstring), and the preview paints'."""
    rows = []
    for f in fresh:
        ms, page = f.get("ms") or {}, f.get("page") or {}
        cast = ms.get("render_reference", 0.0) + ms.get("disparity", 0.0)
        got = page.get("received")
        rows.append(
            {
                "cast": cast,
                "encode": ms.get("encode"),
                "wait_send": None if got is None else got - cast - ms.get("encode", 0.0),
                "decode": page.get("decode"),
                "paint": page.get("paint"),
            }
        )
    out = {k: _median([r[k] for r in rows]) for k in ("cast", "encode", "wait_send", "decode", "paint")}
    prev = [p["ms"] for p in paints if p["kind"] == "preview"]
    out |= {"preview_paint": _median(prev), "preview_paint_p95": _pct(prev, 95)}
    return out


def orbit(url: str, mode: str, poses: int, rate: float, agreement_views: int | None, window=(1400, 1000),
          layers: int = 1, view: int | None = 0) -> dict:  # fmt: skip
    chromium, wait_for = checkout_helper("browser").chromium, checkout_helper("browser").wait_for
    pw = checkout_helper("page_warp")
    agreement_db, page_inputs, page_views, python_views, server_views = (
        pw.agreement_db,
        pw.page_inputs,
        pw.page_views,
        pw.python_views,
        pw.server_views,
    )
    page = url if mode == "client" else url + "?warp=server"
    with chromium(window) as drv:
        drv.get(page)
        wait_for(drv, "return document.body.dataset.stage === 'exact'", 600)
        got = drv.execute_script("return lfServe.mode")
        if got != mode:
            raise RuntimeError(f"the page runs in {got} mode, not {mode} (no WebGL2?)")
        renderer = drv.execute_script("return lfServe.renderer || null")
        if view is not None:  # the view the page shows (its first is the reference view, which warps nothing)
            drv.execute_script(f"lfServe.setView({int(view)})")
            wait_for(drv, f"return lfServe.view === {int(view)}", 30)
        shown = drv.execute_script("return lfServe.view")
        # the orbit runs in the page (a timer at `rate` Hz calling the drag handler's setPose), as pointer events
        # would: inputs driven from here, one WebDriver round trip each, slow down when the page is busy
        drv.set_script_timeout(600)
        t_first, t_last = drv.execute_async_script(ORBIT_JS, poses, rate)
        wait_for(drv, "const f = lfServe.frames; return f.length && f[f.length - 1].stage === 'exact' && "
                      "f[f.length - 1].seq === Math.max(...f.map(x => x.seq || 0))", 600)  # fmt: skip
        frames = drv.execute_script("return lfServe.frames")
        page_paints = drv.execute_script("return lfServe.paints")
        agreement = splat = None
        layer_warp = None if layers == 1 else "splat"  # the server's
        if mode == "client":
            ref, inputs = page_inputs(drv)
            # what the page showed: its last paint of a reference frame (asking layerMethod could change it)
            layer_warp = drv.execute_script("const p = lfServe.paints.filter(p => p.kind === 'reference'); "
                                            "return p.length ? p[p.length - 1].layerWarp : null")  # fmt: skip
            views = page_views(drv, ref, agreement_views or ref["grid"][0] * ref["grid"][1], method=layer_warp,
                               timed=True)  # fmt: skip
            want = python_views(ref, inputs, method=layer_warp or "backward")[views["index"]]
            refs = {r["pos"][0] * ref["grid"][1] + r["pos"][1] for r in inputs}
            skip = [i for i, v in enumerate(views["index"]) if v in refs]
            db, worst = agreement_db(views["pixels"], want, skip=skip)
            agreement = {"db": db, "max_diff_255": worst, "views": len(views["index"]),
                         "view_ms": _median(views["ms"])}  # fmt: skip
            if layers > 1:  # the page's splat against the server's own, of the same pose
                page = page_views(drv, ref, agreement_views or ref["grid"][0] * ref["grid"][1], method="splat",
                                  timed=True)  # fmt: skip
                pose = drv.execute_script("return lfServe.header.camera")
                server = server_views(url, pose, {"layers": layers})[page["index"]]
                sdb, sworst = agreement_db(page["pixels"],
                                           torch.from_numpy(server.astype(np.float32) / 255).permute(0, 3, 1, 2),
                                           skip=skip)  # fmt: skip
                splat = {"db": sdb, "max_diff_255": sworst, "views": len(page["index"]),
                         "view_ms": _median(page["ms"])}  # fmt: skip
    last = max(f["seq"] or 0 for f in frames)
    fresh_stage = "reference" if mode == "client" else "warp"
    fresh = [f for f in frames if f["stage"] == fresh_stage and f["seq"] and f["painted"] >= t_first]
    previews = [f for f in frames if f["stage"] == "preview" and f["seq"] and f["painted"] >= t_first]
    paints = fresh + previews
    t_end = max(f["painted"] for f in paints)
    span = max((t_end - t_first) / 1e3, 1e-9)
    t_last_input = next(f["painted"] - f["latency"] for f in frames if f["seq"] == last and f["latency"] is not None)
    lat_fresh = [f["latency"] for f in fresh if f["latency"] is not None]
    lat_prev = [f["latency"] for f in previews if f["latency"] is not None]
    sizes = [f["bytes"] for f in fresh if f.get("bytes")]

    def after_last(stage):
        hit = [f for f in frames if f["seq"] == last and f["stage"] == stage]
        return hit[0]["painted"] - t_last_input if hit else None

    out = {
        "mode": mode,
        "poses": poses,
        "input_rate_hz": rate,
        "orbit_s": (t_last - t_first) / 1e3,
        "frames_painted": len(paints),
        "fps_paint": len(paints) / span,
        "fps_fresh": len(fresh) / span,
        "latency_ms": {
            "preview": {"p50": _pct(lat_prev, 50), "p95": _pct(lat_prev, 95), "n": len(lat_prev)},
            "fresh": {"p50": _pct(lat_fresh, 50), "p95": _pct(lat_fresh, 95), "n": len(lat_fresh)},
        },
        "bytes_per_frame": float(np.mean(sizes)) if sizes else None,
        "agreement_db": None if agreement is None else agreement["db"],
        "agreement": agreement,
        "refined_ms": after_last("refined"),
        "exact_ms": after_last("exact"),
        "renderer": renderer,
        "layers": layers,
        "view": shown,
        "layer_warp": layer_warp,
        "splat_agreement_db": None if splat is None else splat["db"],
        "splat_agreement": splat,
        "drag_path_ms": drag_path(fresh, page_paints) if mode == "client" else None,
    }
    if mode == "server":  # issue #18's names
        out["fps_warp"] = out["fps_fresh"]
        out["latency_ms"] |= {"p50": _pct(lat_fresh, 50), "p95": _pct(lat_fresh, 95), "n": len(lat_fresh)}
    return out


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


def run(name: str, overrides: list[str], mode: str, args, layers: int = 1) -> dict:
    overrides = [*overrides, f"layers={layers}"]
    print(f"[{name}, {mode}, layers={layers}] starting lfnet-serve {' '.join(overrides)} ...", flush=True)
    proc, url = start_server(overrides)
    try:
        views = None if "display=lkg_portrait" not in overrides else args.lkg_agreement_views
        result = {"name": name, "overrides": overrides,
                  **orbit(url, mode, args.poses, args.rate, views, layers=layers,
                          view=getattr(args, "view", 0))}  # fmt: skip
        result |= stages(url)
        if mode == "server":
            result |= quality(url, {"azimuth": 40.0, "elevation": 10.0})
    finally:
        proc.terminate()
        proc.wait(timeout=60)
    keys = ("fps_paint", "fps_fresh", "latency_ms", "bytes_per_frame", "agreement_db", "refined_ms", "exact_ms",
            "layer_warp", "splat_agreement_db", "drag_path_ms")  # fmt: skip
    print(json.dumps({k: result.get(k) for k in keys}, indent=1), flush=True)
    return result


def compare(runs: list[dict]) -> dict:
    """Client against server mode per scene (same run): the targets of issue #29, met or not."""
    out = {}
    for name in dict.fromkeys(r["name"] for r in runs):
        by = {r["mode"]: r for r in runs if r["name"] == name}
        if set(by) != {"client", "server"}:
            continue
        c, s = by["client"], by["server"]
        share = c["bytes_per_frame"] / s["bytes_per_frame"] if c["bytes_per_frame"] and s["bytes_per_frame"] else None
        fps_target = TARGETS["fps_fresh_lkg"] if "lkg" in name else TARGETS["fps_fresh_256"]
        exact_target = TARGETS["exact_ms_lkg"] if "lkg" in name else TARGETS["exact_ms_256"]
        p95 = c["latency_ms"]["preview"]["p95"]
        out[name] = {
            "bytes_share": share,
            "fps_fresh": {"client": c["fps_fresh"], "server": s["fps_fresh"]},
            "fps_paint": {"client": c["fps_paint"], "server": s["fps_paint"]},
            "latency_p95_ms": {"client_preview": p95, "client_fresh": c["latency_ms"]["fresh"]["p95"],
                               "server": s["latency_ms"]["fresh"]["p95"]},
            "met": {
                "preview_p95_ms": p95 is not None and p95 <= TARGETS["preview_p95_ms"],
                "fps_fresh": c["fps_fresh"] >= fps_target,
                "bytes_share": share is not None and share <= TARGETS["bytes_share"],
                "agreement_db": c["agreement_db"] is not None and c["agreement_db"] >= TARGETS["agreement_db"],
                "refined_ms": c["refined_ms"] is not None and c["refined_ms"] <= TARGETS["refined_ms"],
                "exact_ms": c["exact_ms"] is not None and c["exact_ms"] <= exact_target,
                **({} if c.get("layers", 1) == 1 else {"splat_agreement_db": c["splat_agreement_db"] is not None
                                                       and c["splat_agreement_db"] >= TARGETS["splat_agreement_db"]}),
            },
        }  # fmt: skip
    return out


def unavailable() -> str | None:
    """Why this benchmark cannot run here (no checkout, no Chromium), or ``None``."""
    return no_checkout() or checkout_helper("browser").missing_browser()


def _figures(out: dict) -> tuple[dict, list]:
    figs, tg = {}, []
    for r in out["runs"]:
        key = f"{r['name']}/{r['mode']}"
        figs[f"{key}/fps_paint"] = figure(r["fps_paint"], "1/s")
        figs[f"{key}/fps_fresh"] = figure(r["fps_fresh"], "1/s")
        lat = r["latency_ms"]
        for kind in ("preview", "fresh"):
            figs[f"{key}/latency_{kind}_p50_ms"] = figure(lat[kind]["p50"], "ms", reason="no such frames")
            figs[f"{key}/latency_{kind}_p95_ms"] = figure(lat[kind]["p95"], "ms", reason="no such frames")
        figs[f"{key}/bytes_per_frame"] = figure(r["bytes_per_frame"], "bytes", reason="no frames")
        figs[f"{key}/refined_ms"] = figure(r["refined_ms"], "ms", reason="not painted")
        figs[f"{key}/exact_ms"] = figure(r["exact_ms"], "ms", reason="not painted")
        if r["mode"] == "client":
            lkg = "lkg" in r["name"]
            one = r.get("layers", 1) == 1
            figs[f"{key}/agreement_db"] = figure(r["agreement_db"], "dB", reason="not read back")
            for stage, ms in (r.get("drag_path_ms") or {}).items():
                figs[f"{key}/drag_{stage}_ms"] = figure(ms, "ms", reason="no fresh frames")
            if not one:
                figs[f"{key}/splat_agreement_db"] = figure(r["splat_agreement_db"], "dB", reason="not read back")
                figs[f"{key}/splat_view_ms"] = figure((r.get("splat_agreement") or {}).get("view_ms"), "ms",
                                                      reason="not read back")  # fmt: skip
                tg.append(target(figs, f"{key}/splat_agreement_db", ">=", TARGETS["splat_agreement_db"]))
            if one or not lkg:  # issue #38: one layer on both scenes, and layers=4 previews at 256²
                tg.append(target(figs, f"{key}/latency_preview_p95_ms", "<=", TARGETS["preview_p95_ms"]))
            if one:
                fps = TARGETS["fps_fresh_lkg"] if lkg else TARGETS["fps_fresh_256"]
                tg.append(target(figs, f"{key}/fps_fresh", ">=", fps))
                if not lkg:
                    tg.append(target(figs, f"{key}/bytes_per_frame", "<=", TARGETS["bytes_per_frame_256"]))
            tg += [
                target(figs, f"{key}/agreement_db", ">=", TARGETS["agreement_db"]),
                target(figs, f"{key}/refined_ms", "<=", TARGETS["refined_ms"]),
                target(figs, f"{key}/exact_ms", "<=", TARGETS["exact_ms_lkg"] if lkg else TARGETS["exact_ms_256"]),
            ]
    for name, c in out["comparison"].items():
        figs[f"{name}/bytes_share"] = figure(c["bytes_share"], "x", reason="no frames")
        if "_layers" not in name:  # issue #29's target is for one layer (layers travel as RGBA PNGs)
            tg.append(target(figs, f"{name}/bytes_share", "<=", TARGETS["bytes_share"]))
    return figs, tg


def measure(params: dict, log=print) -> Measured:
    why = unavailable()
    if why:
        raise RuntimeError(why)
    args = SimpleNamespace(**params)
    scenes = [("head_256_8x8", [])] + ([("head_lkg_portrait", ["display=lkg_portrait"])] if params["lkg"] else [])
    runs = [run(name if K == 1 else f"{name}_layers{K}", [*overrides, *params["overrides"]], mode, args, K)
            for name, overrides in scenes for K in params["layers"] for mode in params["modes"]]  # fmt: skip
    out = {"environment": environment(torch.device("cpu")), "targets": TARGETS, "runs": runs,
           "comparison": compare(runs)}  # fmt: skip
    log(json.dumps(out["comparison"], indent=1))
    return Measured(out, *_figures(out))


def runs_table(record: dict) -> str:
    """One row per run: the scene, layers and mode; the layered warp shown; paints and latencies; bytes; the
    agreements; refined and exact after the last input (docs/benchmarks.md, issue #38)."""
    header = [
        "scene",
        "layers",
        "mode",
        "view",
        "layered warp",
        "fresh fps",
        "preview p50 / p95 (ms)",
        "fresh p95 (ms)",
        "bytes / frame",
        "page vs Python (dB)",
        "page splat vs server (dB)",
        "refined (ms)",
        "exact (ms)",
    ]
    rows = []
    for r in record["runs"]:
        lat = r["latency_ms"]
        prev = f"{cell(lat['preview']['p50'])} / {cell(lat['preview']['p95'])}" if r["mode"] == "client" else "–"
        size = cell(None if r["bytes_per_frame"] is None else r["bytes_per_frame"] / 1000, "{:.1f} kB")
        rows.append([r["name"], str(r.get("layers", 1)), r["mode"], str(r.get("view", "–")), r.get("layer_warp") or "–",
                     f"{r['fps_fresh']:.1f}", prev, cell(lat["fresh"]["p95"]), size, cell(r["agreement_db"]),
                     cell(r.get("splat_agreement_db")), cell(r["refined_ms"], "{:.0f}"),
                     cell(r["exact_ms"], "{:.0f}")])  # fmt: skip
    return table(header, "lrlrlrrrrrrrr", rows)


def drag_table(record: dict) -> str:
    """The drag path of each client run: the medians of its fresh reference frames' stages, and the previews."""
    header = ["scene", "layers", "cast", "encode", "wait + send", "decode", "paint (warp)", "preview paint p50 / p95",
              "splat ms / view"]  # fmt: skip
    rows = []
    for r in record["runs"]:
        d = r.get("drag_path_ms")
        if r["mode"] != "client" or not d:
            continue
        c = {k: cell(v) for k, v in d.items()}
        rows.append([r["name"], str(r.get("layers", 1)), c["cast"], c["encode"], c["wait_send"], c["decode"],
                     c["paint"], f"{c['preview_paint']} / {c['preview_paint_p95']}",
                     cell((r.get("splat_agreement") or {}).get("view_ms"))])  # fmt: skip
    return table(header, "lrrrrrrrr", rows)


FULL = {"poses": 60, "rate": 20.0, "lkg": True, "modes": ["client", "server"], "layers": [1, 4],
        "lkg_agreement_views": 12, "overrides": [], "view": 0}  # fmt: skip
SMOKE = ["camera.width=32", "camera.height=32", "camera.rows=3", "camera.cols=3", "volume.shape=[32,32,32]"]

BENCHMARK = Benchmark(
    name="serve",
    purpose="lfnet-serve as a user sees it: paints/s, input-to-paint latency, bytes, agreement, client vs server",
    sweeps="the default head (256² 8×8) and lkg_portrait, layers 1 and 4; client (WebGL2 warp) and server mode; "
    "a 60-pose orbit",
    measure=measure,
    full=FULL,
    smoke={**FULL, "poses": 4, "lkg": False, "layers": [2], "overrides": SMOKE},
    tables=lambda record: {"runs": runs_table(record), "drag": drag_table(record)},
    script="scripts/bench_serve.py",
    available=unavailable,
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_serve.json"))
    ap.add_argument("--poses", type=int, default=60)
    ap.add_argument("--rate", type=float, default=20.0, help="orbit inputs per second")
    ap.add_argument("--no-lkg", action="store_true", help="skip the display=lkg_portrait runs")
    ap.add_argument("--modes", nargs="+", default=["client", "server"], choices=["client", "server"])
    ap.add_argument("--lkg-agreement-views", type=int, default=12, help="views read back for the lkg agreement")
    ap.add_argument("--layers", type=int, nargs="+", default=[1, 4], help="the layer counts to run")
    args = ap.parse_args(argv)
    reason = unavailable()
    if reason:
        sys.exit(f"error: {reason}")
    params = {"poses": args.poses, "rate": args.rate, "lkg": not args.no_lkg, "modes": args.modes,
              "layers": args.layers, "lkg_agreement_views": args.lkg_agreement_views, "overrides": [],
              "view": 0}  # fmt: skip
    run_to_file(BENCHMARK, params, args.out)


if __name__ == "__main__":
    main()
