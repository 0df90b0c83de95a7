"""``ome_zarr`` (issue #37, part 5): an OME-Zarr pyramid of a CT-like volume, converted and explored.

For one ``side³`` int16 CT-like ``.npy`` (the ``volume_prep`` entry's phantom), in fresh processes (each timed from
outside: wall seconds and peak resident memory by ``/usr/bin/time``):

- ``lfnet-convert`` into an OME-NGFF 0.5 pyramid (sharded, zstd, 2× means), against reading the source once;
- ``lfnet-synth gif=false`` on the pyramid, the whole volume in view (the default 8×8 grid at 256²) and a 4× zoom
  (``camera.fov_deg=7.5``): the command to its files, its peak, the level and region chosen and the bytes read;
- ``volume.level=auto`` against ``volume.level=0`` at ``psnr_size²`` views, on a pyramid written by ome-zarr-py as
  OME-NGFF 0.4 (y and x halved, z kept): the PSNR of the auto level's light field against level 0's.

    python scripts/bench_ome_zarr.py --side 512 --out runs/bench_ome_zarr.json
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

__all__ = ["BENCHMARK", "main", "measure"]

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


def measure(params: dict, log=print) -> Measured:
    side, psnr_size = int(params["side"]), int(params["psnr_size"])
    work = Path(tempfile.mkdtemp(prefix="bench_ome_zarr_"))
    try:
        raw = work / f"ct{side}.npy"
        write_ct(raw, side)
        t0 = time.perf_counter()
        float(np.load(raw, mmap_mode="r").sum(dtype=np.float64))  # the source read once (a mapped file, cold-ish)
        read_s = time.perf_counter() - t0
        pyr = work / f"ct{side}.ome.zarr"
        log(f"ome_zarr: {side}³ int16")
        conv = _timed([str(_BIN / "lfnet-convert"), str(raw), str(pyr)], log)
        small = [] if params["camera"] is None else list(params["camera"])
        whole = _synth(pyr, work / "whole", small, log)
        zoom = _synth(pyr, work / "zoom", [*small, "camera.fov_deg=7.5"], log)
        v04 = work / f"ct{side}_v04.zarr"
        _omezarr_py(raw, v04)
        view = [f"camera.width={psnr_size}", f"camera.height={psnr_size}"]
        auto = _synth(v04, work / "auto", view, log)
        fine = _synth(v04, work / "fine", [*view, "volume.level=0"], log)
        with np.load(work / "auto" / "lightfield.npz") as a, np.load(work / "fine" / "lightfield.npz") as b:
            psnr = _psnr(a["lightfield"], b["lightfield"])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    figures = {
        "convert_s": figure(conv["wall_s"], "s"),
        "convert_peak_bytes": figure(conv["peak_bytes"], "bytes"),
        "read_source_once_s": figure(read_s, "s"),
        "convert_over_read": figure(conv["wall_s"] / max(read_s, 1e-9), "x"),
        "whole_wall_s": figure(whole["wall_s"], "s"),
        "whole_peak_bytes": figure(whole["peak_bytes"], "bytes"),
        "whole_level": figure(whole["level"], ""),
        "whole_bytes_read": figure(whole["bytes_read"], "bytes"),
        "zoom_wall_s": figure(zoom["wall_s"], "s"),
        "zoom_peak_bytes": figure(zoom["peak_bytes"], "bytes"),
        "zoom_level": figure(zoom["level"], ""),
        "zoom_bytes_read": figure(zoom["bytes_read"], "bytes"),
        "auto_level": figure(auto["level"], ""),
        "psnr_auto_vs_level0_db": figure(psnr, "dB", reason="identical light fields" if psnr is None else None),
    }
    targets = [target(figures, "psnr_auto_vs_level0_db", ">=", 40.0), target(figures, "whole_wall_s", "<=", 10.0),
               target(figures, "zoom_wall_s", "<=", 10.0),
               target(figures, "convert_peak_bytes", "<=", 2e9)]  # fmt: skip
    data = {"side": side, "convert": conv, "read_source_once_s": read_s, "whole": whole, "zoom": zoom,
            "auto": auto, "level0": fine, "psnr_auto_vs_level0_db": psnr, "cpu_count": os.cpu_count()}  # fmt: skip
    return Measured(data, figures, targets)


FULL = {"side": 512, "psnr_size": 128, "camera": None}
SMOKE_CAMERA = ["camera.width=24", "camera.height=20", "camera.rows=3", "camera.cols=3"]

BENCHMARK = Benchmark(
    name="ome_zarr",
    purpose="OME-Zarr pyramids: conversion time and peak, the command on a pyramid (whole, 4x zoom), auto vs level 0",
    sweeps="one int16 CT-like volume (512³): lfnet-convert, lfnet-synth whole and zoomed, ome-zarr-py 0.4 auto/level 0",
    measure=measure,
    full=FULL,
    smoke={"side": 40, "psnr_size": 16, "camera": SMOKE_CAMERA},
    script="scripts/bench_ome_zarr.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--side", type=int, default=FULL["side"])
    ap.add_argument("--psnr-size", type=int, default=FULL["psnr_size"])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_ome_zarr.json"))
    args = ap.parse_args(argv)
    run_to_file(BENCHMARK, {"side": args.side, "psnr_size": args.psnr_size}, args.out)
