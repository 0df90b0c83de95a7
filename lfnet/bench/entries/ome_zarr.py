"""``ome_zarr`` (issue #37, part 5): OME-Zarr pyramids of CT-like volumes and of a real head CT, converted and
explored, in one run.

Every command runs in a fresh process, timed from outside (wall seconds and peak resident memory by
``/usr/bin/time``). For each side of ``sides`` (the run of record: 512, 1024, 2048), an int16 CT-like volume (the
``volume_prep`` entry's phantom: air, a soft-tissue ball in a bone shell, 20 HU of noise):

- **the pyramid**: from a ``.npy`` through ``lfnet-convert`` (OME-NGFF 0.5, sharded, zstd, 2× means), against reading
  the source once (a mapped file); or, for the sides of ``procedural``, written straight from the phantom's formula,
  slab by slab (no source file: how the 2048³ is made without a 16 GiB array; its cost is the conversion's);
- **the first light field**: ``lfnet-synth gif=false`` on the pyramid, the whole volume in view (the default 8×8
  grid at 256²): the command to its files, its peak, the level and region chosen and the bytes read;
- **a 4× zoom** (``camera.fov_deg=7.5``): the same, and whether its level is finer than the whole view's;
- for the sides of ``psnr_sides``: ``volume.level=auto`` against ``volume.level=0`` at ``psnr_size²`` views on a
  pyramid written by ome-zarr-py as OME-NGFF 0.4 (y and x halved, z kept): the PSNR of the auto level's light field
  against level 0's (level 0 is the whole full-resolution volume: the ground truth);
- for the sides of ``serve_sides``: ``lfnet-serve`` on the pyramid, one client in client-warp mode
  (:func:`lfnet.bench.serve_probe.probe`): the first frame from the server's start, and for each camera message of
  ``serve_moves`` (a 20° turn, then a zoom via ``distance``) the time from sending it to its still frame at the finer
  level; the drag (coarse) and still levels.

And ``real`` (Debian's head CT ``Cranium.inv3``, skipped with a reason when absent): ``lfnet-convert`` (time and
peak, against reading the project once), ``lfnet-synth`` on its pyramid (wall, peak, level) and, with
``real_psnr``, the auto level against level 0 at ``psnr_size²``.

Targets (issue #37, a side each: ``target_sides``): the 512³ ome-zarr-py auto level ≥ 40 dB against level 0; the
1024³ conversion ≤ 2× one read of the source, peak ≤ 2 GB; the 2048³ first light field ≤ 10 s within 2.5 GB, its
zoom ≤ 10 s within 3 GB at a finer level; serve on the 2048³: the first frame ≤ 8 s, each still view ≤ 3 s after
its input.

``chunk`` is the pyramids' chunk edge (64; the smoke run's 16, so that its 64³ has levels to choose from). With
``dir`` and ``keep`` the pyramids stay; ``reuse`` then takes a pyramid already there instead of writing it
again (its conversion is not measured: the 2048³ write is ~12 of the run's ~20 minutes).

    lfnet-bench run ome_zarr --out docs/results/bench
    python scripts/bench_ome_zarr.py --out runs/bench_ome_zarr.json
    python scripts/bench_ome_zarr.py --sides 2048 --procedural 2048 --dir /tmp/big --keep --out runs/oz2048.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lfnet.bench.entries.volume_prep import write_ct
from lfnet.bench.record import figure, target
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file

__all__ = ["BENCHMARK", "main", "measure", "tables"]

_BIN = Path(sys.executable).parent


def _timed(args: list[str], log) -> dict:
    """Run a console script in a fresh process: wall seconds and peak resident bytes (``/usr/bin/time``)."""
    t0 = time.perf_counter()
    proc = subprocess.run(["/usr/bin/time", "-f", "BENCH_TIME %e %M", *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed: {proc.stderr.strip()[-400:]}")
    line = [x for x in proc.stderr.splitlines() if x.startswith("BENCH_TIME")][-1].split()
    log(f"  {Path(args[0]).name} {' '.join(args[1:])}: {wall:.1f} s, peak {int(line[2]) / 1e6:.2f} GB")
    return {"wall_s": wall, "peak_bytes": int(line[2]) * 1024}


def _synth(src: Path, out: Path, extra: list[str], log) -> dict:
    run = _timed([str(_BIN / "lfnet-synth"), f"volume.path={src}", f"out={out}", "gif=false", *extra], log)
    prep = json.loads((out / "timings.json").read_text())["prepare"]
    return {**run, **{k: prep.get(k) for k in ("level", "region", "bytes_read", "cache_hits", "levels")}}


def _psnr(a: np.ndarray, b: np.ndarray) -> float | None:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return None if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def _omezarr_py(raw_path: Path, out: Path) -> None:
    import zarr
    from ome_zarr.format import FormatV04
    from ome_zarr.io import parse_url
    from ome_zarr.writer import write_image

    data = np.load(raw_path)
    store = parse_url(str(out), mode="w", fmt=FormatV04()).store
    write_image(data, group=zarr.group(store=store, zarr_format=2), axes="zyx", fmt=FormatV04(), scale_factors=(2, 4))


class ProceduralCT:
    """The ``volume_prep`` phantom (:func:`write_ct`'s formula: air, a soft-tissue ball in a bone shell, 20 HU of
    noise) made slab by slab on request: a ``side³`` source for :func:`lfnet.io.write_ome_zarr` that never
    exists whole (2048³ would be 16 GiB)."""

    def __init__(self, side: int, seed: int = 0) -> None:
        self.shape, self.ndim, self.dtype, self.seed = (side, side, side), 3, np.dtype(np.int16), seed

    def __getitem__(self, key):
        z = key[0] if isinstance(key, tuple) else key
        n = self.shape[0]
        c = (n - 1) / 2
        y, x = np.mgrid[0:n, 0:n].astype(np.float32)
        r2 = (x - c) ** 2 + (y - c) ** 2
        out = np.empty((z.stop - z.start, n, n), np.int16)
        for i, k in enumerate(range(z.start, z.stop)):
            r = np.sqrt(r2 + (k - c) ** 2) / (0.45 * n)
            slab = np.full((n, n), -1000.0, np.float32)
            slab[r < 1.0] = 40.0
            slab[(r >= 0.9) & (r < 1.0)] = 900.0
            slab += np.random.default_rng([self.seed, k]).normal(0.0, 20.0, (n, n)).astype(np.float32)
            out[i] = slab.astype(np.int16)
        return out


def write_procedural(out: str, side: int, chunk: int = 64) -> None:
    """:class:`ProceduralCT` of ``side`` written as an OME-Zarr pyramid at ``out`` (with a progress bar)."""
    from lfnet.io.ome_zarr.write import write_ome_zarr

    write_ome_zarr(ProceduralCT(side), out, overwrite=True, chunk=chunk, progress=True)


#: Debian's head CT (``invesalius-examples``): the real volume
REAL = "/usr/share/doc/invesalius-examples/examples/Cranium.inv3"
#: the side each of issue #37's targets is set for (module docstring)
TARGET_SIDES = {"psnr": 512, "convert": 1024, "synth": 2048, "serve": 2048}
#: the camera messages of the serve probe, sent in turn: a 20° turn, then a zoom (the eye 0.5 from the volume's front)
SERVE_MOVES = {"turn": {"azimuth": 20.0}, "zoom": {"distance": 1.0}}


def _complete(pyr: Path) -> bool:
    """Whether ``pyr`` is a whole OME-Zarr pyramid (one an earlier ``keep`` run left)."""
    from lfnet.io.ome_zarr.read import open_pyramid

    try:
        open_pyramid(pyr)
    except Exception:  # absent, half-written or not a pyramid: write it again
        return False
    return True


def _pyramid(side: int, work: Path, procedural: bool, reuse: bool, chunk: int, log) -> dict:
    """The side's pyramid: written (procedurally or by ``lfnet-convert`` from a ``.npy``), or an earlier one reused."""
    pyr, raw = work / f"ct{side}.ome.zarr", work / f"ct{side}.npy"
    out = {"path": pyr, "raw": None if procedural else raw, "convert": None, "read_source_once_s": None,
           "how": "procedural" if procedural else "lfnet-convert", "reused": False}  # fmt: skip
    if not procedural and not (reuse and raw.is_file()):
        write_ct(raw, side)
    if reuse and _complete(pyr):
        log(f"  reusing {pyr}")
        return {**out, "reused": True}
    if procedural:  # no source file: the pyramid written straight from the formula (the conversion's own cost)
        code = "from lfnet.bench.entries.ome_zarr import write_procedural; "
        code += f"write_procedural({str(pyr)!r}, {side}, {chunk})"
        out["convert"] = _timed([sys.executable, "-c", code], log)
    else:
        t0 = time.perf_counter()
        float(np.load(raw, mmap_mode="r").sum(dtype=np.float64))  # the source read once (a mapped file)
        out["read_source_once_s"] = time.perf_counter() - t0
        out["convert"] = _timed(
            [str(_BIN / "lfnet-convert"), str(raw), str(pyr), "overwrite=true", f"chunk={chunk}"], log
        )
    return out


def _auto_vs_level0(pyr: Path, work: Path, psnr_size: int, log) -> dict:
    """``volume.level=auto`` against ``volume.level=0`` on ``pyr`` at ``psnr_size²`` views: both runs and the PSNR."""
    view = [f"camera.width={psnr_size}", f"camera.height={psnr_size}"]
    auto = _synth(pyr, work / "auto", view, log)
    fine = _synth(pyr, work / "fine", [*view, "volume.level=0"], log)
    with np.load(work / "auto" / "lightfield.npz") as a, np.load(work / "fine" / "lightfield.npz") as b:
        psnr = _psnr(a["lightfield"], b["lightfield"])
    return {"auto": auto, "level0": fine, "psnr_auto_vs_level0_db": psnr}


def _serve(pyr: Path, camera: list[str], params: dict, log) -> dict:
    from lfnet.bench.serve_probe import probe

    moves = dict(params["serve_moves"])
    got = probe(pyr, camera, list(moves.values()), exact=bool(params["serve_exact"]),
                timeout=float(params["serve_timeout_s"]))  # fmt: skip
    got["moves"] = {name: m for name, m in zip(moves, got["moves"])}
    log(
        f"  lfnet-serve: first frame {got['first_frame_s']:.1f} s (level {got['drag_level']}), still "
        f"{got['first_still_s']:.1f} s (level {got['first_still_level']}); "
        + ", ".join(f"{k} {m['still_s']:.1f} s (level {m['still_level']})" for k, m in got["moves"].items())
    )
    return got


def _side(side: int, work: Path, params: dict, log) -> dict:
    camera = [] if params["camera"] is None else list(params["camera"])
    procedural = side in params["procedural"]
    log(f"ome_zarr: {side}³ int16{' (procedural, written slab by slab)' if procedural else ''}")
    pyr = _pyramid(side, work, procedural, bool(params.get("reuse")), int(params["chunk"]), log)
    out = {
        "side": side,
        **{k: v for k, v in pyr.items() if k not in ("path", "raw")},
        "serve_moves": list(params["serve_moves"]),
    }
    out["whole"] = _synth(pyr["path"], work / f"whole{side}", camera, log)
    out["zoom"] = _synth(pyr["path"], work / f"zoom{side}", [*camera, "camera.fov_deg=7.5"], log)
    out["auto"] = out["level0"] = out["psnr_auto_vs_level0_db"] = None
    if side in params["psnr_sides"]:
        if procedural:
            out["psnr_skipped"] = "procedural: ome-zarr-py writes from an array in memory"
        else:
            v04 = work / f"ct{side}_v04.zarr"
            if not (params.get("reuse") and _complete(v04)):
                shutil.rmtree(v04, ignore_errors=True)
                _omezarr_py(pyr["raw"], v04)
            out |= _auto_vs_level0(v04, work / f"psnr{side}", int(params["psnr_size"]), log)
    out["serve"] = None
    if side in params["serve_sides"]:
        try:
            out["serve"] = _serve(pyr["path"], camera, params, log)
        except Exception as exc:  # a server that fails or stalls: said in the record, the run goes on
            out["serve"] = {"failed": " ".join(f"{type(exc).__name__}: {exc}".split())[:500]}
            log(f"  lfnet-serve failed: {out['serve']['failed']}")
    return out


def _real(params: dict, work: Path, log) -> dict:
    path = params.get("real")
    if not path:
        return {"skipped": "not asked for (real=null)"}
    path = Path(path)
    if not path.is_file():
        return {"path": str(path), "skipped": f"{path} is absent (Debian's invesalius-examples is not installed)"}
    from lfnet.io.readers import read_raw

    log(f"ome_zarr: the real volume {path.name}")
    t0 = time.perf_counter()
    got = read_raw(path)
    raw, spacing = got.data, got.spacing
    read_s = time.perf_counter() - t0
    pyr = work / "real.ome.zarr"
    conv = _timed([str(_BIN / "lfnet-convert"), str(path), str(pyr), "overwrite=true", f"chunk={params['chunk']}"], log)
    from lfnet.io.ome_zarr.read import open_pyramid

    levels = [list(lv.shape) for lv in open_pyramid(pyr).levels]
    camera = [] if params["camera"] is None else list(params["camera"])
    out = {"path": str(path), "shape": list(raw.shape), "dtype": str(raw.dtype), "spacing": [float(s) for s in spacing],
           "levels": levels, "read_source_once_s": read_s, "convert": conv,
           "whole": _synth(pyr, work / "real_whole", camera, log)}  # fmt: skip
    del raw, got
    if params.get("real_psnr"):
        out |= _auto_vs_level0(pyr, work / "real_psnr", int(params["psnr_size"]), log)
    return out


def _side_figures(s: dict) -> dict:
    side, conv, read_s = s["side"], s["convert"], s["read_source_once_s"]
    no_conv = "reused: written by an earlier run" if s["reused"] else None
    no_read = no_conv or ("procedural: no source file" if read_s is None else None)
    figs = {
        "convert_s": figure(None if conv is None else conv["wall_s"], "s", reason=no_conv),
        "convert_peak_bytes": figure(None if conv is None else conv["peak_bytes"], "bytes", reason=no_conv),
        "read_source_once_s": figure(read_s, "s", reason=no_read),
        "convert_over_read": figure(
            None if read_s is None or conv is None else conv["wall_s"] / max(read_s, 1e-9), "x", reason=no_read
        ),
    }
    for view in ("whole", "zoom"):
        v = s[view]
        figs |= {
            f"{view}_wall_s": figure(v["wall_s"], "s"),
            f"{view}_peak_bytes": figure(v["peak_bytes"], "bytes"),
            f"{view}_level": figure(v["level"], ""),
            f"{view}_bytes_read": figure(v["bytes_read"], "bytes"),
        }
    finer = (
        None if s["whole"]["level"] is None or s["zoom"]["level"] is None else s["whole"]["level"] - s["zoom"]["level"]
    )
    figs["zoom_finer_levels"] = figure(finer, "levels", reason="no level recorded")
    if s.get("psnr_skipped") or s["auto"] is not None:
        why = s.get("psnr_skipped") or "identical light fields"
        figs["auto_level"] = figure(None if s["auto"] is None else s["auto"]["level"], "", reason=why)
        figs["psnr_auto_vs_level0_db"] = figure(s["psnr_auto_vs_level0_db"], "dB", reason=why)
    sv = s["serve"]
    if sv is not None and "failed" in sv:
        why = f"lfnet-serve failed: {sv['failed']}"
        figs |= {f"serve_{k}": figure(None, u, reason=why) for k, u in (("first_frame_s", "s"), ("first_still_s", "s"))}
        figs |= {f"serve_{m}_still_s": figure(None, "s", reason=why) for m in s["serve_moves"]}
    elif sv is not None:
        figs |= {"serve_first_frame_s": figure(sv["first_frame_s"], "s"),
                 "serve_first_still_s": figure(sv["first_still_s"], "s"),
                 "serve_drag_level": figure(sv["drag_level"], ""),
                 "serve_first_still_level": figure(sv["first_still_level"], ""),
                 "serve_peak_bytes": figure(sv["peak_bytes"], "bytes", reason="no /proc status")}  # fmt: skip
        for name, m in sv["moves"].items():
            figs |= {
                f"serve_{name}_still_s": figure(m["still_s"], "s"),
                f"serve_{name}_still_level": figure(m["still_level"], ""),
                f"serve_{name}_exact_s": figure(m["exact_s"], "s", reason="not waited for (serve_exact=false)"),
            }
    return {f"{side}/{k}": v for k, v in figs.items()}


def _real_figures(r: dict) -> dict:
    why = r.get("skipped")
    conv, whole = r.get("convert") or {}, r.get("whole") or {}
    no_psnr = why or ("identical light fields" if "auto" in r else "not asked for (real_psnr=false)")
    figs = {
        "convert_s": figure(conv.get("wall_s"), "s", reason=why),
        "convert_peak_bytes": figure(conv.get("peak_bytes"), "bytes", reason=why),
        "read_source_once_s": figure(r.get("read_source_once_s"), "s", reason=why),
        "whole_wall_s": figure(whole.get("wall_s"), "s", reason=why),
        "whole_peak_bytes": figure(whole.get("peak_bytes"), "bytes", reason=why),
        "whole_level": figure(whole.get("level"), "", reason=why),
        "whole_bytes_read": figure(whole.get("bytes_read"), "bytes", reason=why),
        "auto_level": figure((r.get("auto") or {}).get("level"), "", reason=no_psnr),
        "psnr_auto_vs_level0_db": figure(r.get("psnr_auto_vs_level0_db"), "dB", reason=no_psnr),
    }
    return {f"real/{k}": v for k, v in figs.items()}


def _targets(figures: dict, sides: dict, sizes: dict, moves) -> list:
    """Issue #37's targets, each on its side (``target_sides``), for the sides this run measured."""
    want = {
        "psnr": [("psnr_auto_vs_level0_db", ">=", 40.0)],
        "convert": [("convert_over_read", "<=", 2.0), ("convert_peak_bytes", "<=", 2e9)],
        "synth": [
            ("whole_wall_s", "<=", 10.0),
            ("whole_peak_bytes", "<=", 2.5e9),
            ("zoom_wall_s", "<=", 10.0),
            ("zoom_peak_bytes", "<=", 3e9),
            ("zoom_finer_levels", ">=", 1),
        ],
        "serve": [("serve_first_frame_s", "<=", 8.0), *((f"serve_{m}_still_s", "<=", 3.0) for m in moves)],
    }
    out = []
    for role, rows in want.items():
        side = sizes.get(role)
        for name, op, bound in rows:
            if str(side) in sides and f"{side}/{name}" in figures:
                out.append(target(figures, f"{side}/{name}", op, bound))
    return out


def measure(params: dict, log=print) -> Measured:
    sides = [int(s) for s in params["sides"]]
    work = Path(params.get("dir") or tempfile.mkdtemp(prefix="bench_ome_zarr_"))
    work.mkdir(parents=True, exist_ok=True)
    got: dict[str, dict] = {}
    try:
        for side in sides:
            got[str(side)] = _side(side, work, params, log)
            if not params.get("keep"):  # (the 2048³ pyramid is 9 GB: one side's files at a time)
                for name in (f"ct{side}.npy", f"ct{side}.ome.zarr", f"ct{side}_v04.zarr", f"whole{side}",
                             f"zoom{side}", f"psnr{side}"):  # fmt: skip
                    p = work / name
                    shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        try:
            real = _real(params, work, log)
        except Exception as exc:  # a real file lfnet cannot convert or render: said in the record
            real = {
                "path": str(params.get("real")),
                "skipped": " ".join(f"failed: {type(exc).__name__}: {exc}".split())[:500],
            }
            log(f"  the real volume: {real['skipped']}")
    finally:
        if not params.get("keep"):
            shutil.rmtree(work, ignore_errors=True)
    figures = {}
    for s in got.values():
        figures |= _side_figures(s)
    figures |= _real_figures(real)
    targets = _targets(figures, got, dict(params["target_sides"]), list(params["serve_moves"]))
    first = got[str(sides[0])]  # the fields the one-side script wrote, at the top level
    data = {"side": first["side"], "convert": first["convert"], "read_source_once_s": first["read_source_once_s"],
            "whole": first["whole"], "zoom": first["zoom"], "auto": first["auto"], "level0": first["level0"],
            "psnr_auto_vs_level0_db": first["psnr_auto_vs_level0_db"], "cpu_count": os.cpu_count(),
            "sides": got, "real": real}  # fmt: skip
    return Measured(data, figures, targets)


# ------------------------------------------------------------------ tables (docs/benchmarks.md)
def _gb(b) -> str:
    return "–" if b is None else f"{b / 1e9:.2f} GB"


def _mb(b) -> str:
    return "–" if b is None else f"{b / 1e6:.0f} MB"


def _s(x) -> str:
    return "–" if x is None else f"{x:.1f} s"


def _verdict(record: dict, names: list[str]) -> str:
    rows = [t for t in record.get("targets", []) if t["figure"] in names]
    if not rows:
        return ""
    word = {True: "met", False: "**missed**", None: "not measured"}
    return "; ".join(f"{t['target']}: {word[t['passed']]}" for t in rows)


def _run(v: dict | None) -> str:
    if not v:
        return "–"
    region = v.get("region")
    where = "" if region is None else ", region " + " × ".join(f"{a}–{b}" for a, b in region)
    return f"{_s(v['wall_s'])} / {_gb(v['peak_bytes'])}; level {v.get('level')}{where}, {_mb(v.get('bytes_read'))} read"


def side_table(record: dict, side: str) -> str:
    """One side of the run: the pyramid's making, the first light field, the zoom, auto vs level 0, serve."""
    s = record["sides"][side]
    p = f"{side}/"
    conv = s["convert"]
    made = "reused" if s["reused"] else f"{_s(conv['wall_s'])} / {_gb(conv['peak_bytes'])}"
    lines = ["| measure | value | target |", "|---|---:|---|",
             f"| the pyramid ({s['how']}): wall / peak | {made} | "
             f"{_verdict(record, [p + 'convert_peak_bytes'])} |"]  # fmt: skip
    if s["read_source_once_s"] is not None and conv is not None:
        ratio = conv["wall_s"] / max(s["read_source_once_s"], 1e-9)
        lines.append(f"| reading the source once / the conversion's multiple of it | {s['read_source_once_s']:.2f} s / "
                     f"{ratio:.0f}× | {_verdict(record, [p + 'convert_over_read'])} |")  # fmt: skip
    lines.append(f"| `lfnet-synth gif=false`, the whole volume: wall / peak | {_run(s['whole'])} | "
                 f"{_verdict(record, [p + 'whole_wall_s', p + 'whole_peak_bytes'])} |")  # fmt: skip
    lines.append(
        f"| the same, 4× zoom (`camera.fov_deg=7.5`) | {_run(s['zoom'])} | "
        f"{_verdict(record, [p + 'zoom_wall_s', p + 'zoom_peak_bytes', p + 'zoom_finer_levels'])} |"
    )
    if s.get("psnr_skipped"):
        lines.append(f"| `volume.level=auto` against level 0 | – ({s['psnr_skipped']}) | |")
    elif s["auto"] is not None:
        db = s["psnr_auto_vs_level0_db"]
        lines.append(f"| ome-zarr-py 0.4 pyramid: `volume.level=auto` (level {s['auto']['level']}) against level 0 | "
                     f"{'identical' if db is None else f'{db:.1f} dB'} | "
                     f"{_verdict(record, [p + 'psnr_auto_vs_level0_db'])} |")  # fmt: skip
    sv = s.get("serve")
    if sv and "failed" in sv:
        lines.append(f"| `lfnet-serve` (client warp) | – (failed: {sv['failed']}) | "
                     f"{_verdict(record, [p + 'serve_first_frame_s'])} |")  # fmt: skip
    elif sv:
        lines.append(f"| `lfnet-serve` (client warp): first frame (drag level) / the first view still (its level) | "
                     f"{_s(sv['first_frame_s'])} (level {sv['drag_level']}) / {_s(sv['first_still_s'])} "
                     f"(level {sv['first_still_level']}); server peak {_gb(sv.get('peak_bytes'))} | "
                     f"{_verdict(record, [p + 'serve_first_frame_s'])} |")  # fmt: skip
        for name, m in sv["moves"].items():
            msg = ", ".join(f"{k} {v:g}" for k, v in m["message"].items())
            exact = "" if m.get("exact_s") is None else f"; exact {_s(m['exact_s'])}"
            region = (
                "" if not m.get("still_region") else " region " + " × ".join(f"{a}–{b}" for a, b in m["still_region"])
            )
            lines.append(
                f"| … {name} ({msg}): the still view after the input (its level) | {_s(m['still_s'])} "
                f"(level {m['still_level']}{region}){exact} | {_verdict(record, [f'{p}serve_{name}_still_s'])} |"
            )
    return "\n".join(lines)


def real_table(record: dict) -> str:
    """The real volume: conversion, the first light field on its pyramid, auto vs level 0."""
    r = record.get("real") or {}
    if r.get("skipped"):
        return f"Skipped: {r['skipped']}."
    conv = r["convert"]
    lines = ["| measure | value |", "|---|---:|",
             f"| {Path(r['path']).name}: {' × '.join(map(str, r['shape']))} {r['dtype']}, levels "
             f"{', '.join('×'.join(map(str, lv)) for lv in r['levels'])} | |",
             f"| `lfnet-convert`: wall / peak (reading the project once) | {_s(conv['wall_s'])} / "
             f"{_gb(conv['peak_bytes'])} ({_s(r['read_source_once_s'])}) |",
             f"| `lfnet-synth gif=false` on the pyramid: wall / peak | {_run(r['whole'])} |"]  # fmt: skip
    if r.get("auto") is not None:
        db = r["psnr_auto_vs_level0_db"]
        lines.append(f"| `volume.level=auto` (level {r['auto']['level']}) against level 0 | "
                     f"{'identical' if db is None else f'{db:.1f} dB'} |")  # fmt: skip
    return "\n".join(lines)


def tables(record: dict) -> dict[str, str]:
    """``{"side512": ..., "side1024": ..., "real": ...}``: a table per side and one for the real volume."""
    out = {f"side{side}": side_table(record, side) for side in record.get("sides", {})}
    if "real" in record:
        out["real"] = real_table(record)
    return out


FULL = {"sides": [512, 1024, 2048], "procedural": [2048], "psnr_sides": [512], "serve_sides": [512, 1024, 2048],
        "psnr_size": 128, "camera": None, "serve_moves": SERVE_MOVES, "serve_exact": False, "serve_timeout_s": 300,
        "real": REAL, "real_psnr": True, "chunk": 64, "target_sides": TARGET_SIDES, "dir": None, "keep": False,
        "reuse": False}  # fmt: skip
SMOKE_CAMERA = ["camera.width=24", "camera.height=20", "camera.rows=3", "camera.cols=3"]
SMOKE = {**FULL, "sides": [40, 64], "procedural": [64], "psnr_sides": [40], "serve_sides": [64], "psnr_size": 16,
         "camera": SMOKE_CAMERA, "chunk": 16, "serve_exact": True, "serve_timeout_s": 120, "real": None,
         "target_sides": {"psnr": 40, "convert": 40, "synth": 64, "serve": 64}}  # fmt: skip

BENCHMARK = Benchmark(
    name="ome_zarr",
    purpose="OME-Zarr pyramids: conversion, first light field, 4x zoom, auto vs level 0, lfnet-serve, a real CT",
    sweeps="int16 CT-like volumes of 512³ and 1024³ (lfnet-convert) and 2048³ (procedural); lfnet-synth whole and "
    "zoomed; ome-zarr-py 0.4 auto/level 0 (512³); lfnet-serve client warp; Debian's Cranium.inv3",
    measure=measure,
    full=FULL,
    smoke=SMOKE,
    tables=tables,
    script="scripts/bench_ome_zarr.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sides", type=int, nargs="+", default=FULL["sides"])
    ap.add_argument("--side", type=int, default=None, help="one side only (the old command line: --sides SIDE)")
    ap.add_argument(
        "--procedural",
        type=int,
        nargs="*",
        default=None,
        help="the sides written from the formula, slab by slab (default: 2048; bare: every side)",
    )
    ap.add_argument("--serve-sides", type=int, nargs="*", default=None, help="sides lfnet-serve runs on (default: all)")
    ap.add_argument("--psnr-size", type=int, default=FULL["psnr_size"])
    ap.add_argument("--no-real", action="store_true", help="skip the real volume (Cranium.inv3)")
    ap.add_argument("--dir", type=Path, default=None, help="work folder (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the work folder (the pyramids)")
    ap.add_argument("--reuse", action="store_true", help="reuse the pyramids a --keep run left in --dir")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_ome_zarr.json"))
    args = ap.parse_args(argv)
    sides = [args.side] if args.side is not None else args.sides
    procedural = FULL["procedural"] if args.procedural is None else args.procedural or sides
    params = {"sides": sides, "procedural": procedural, "psnr_size": args.psnr_size,
              "serve_sides": sides if args.serve_sides is None else args.serve_sides,
              "real": None if args.no_real else REAL, "dir": None if args.dir is None else str(args.dir),
              "keep": args.keep, "reuse": args.reuse}  # fmt: skip
    run_to_file(BENCHMARK, params, args.out)
