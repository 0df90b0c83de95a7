"""``ome_zarr`` (issue #37, part 5): an OME-Zarr pyramid of a CT-like volume, converted and explored.

For one ``side³`` int16 CT-like ``.npy`` (the ``volume_prep`` entry's phantom), in fresh processes (each timed from
outside: wall seconds and peak resident memory by ``/usr/bin/time``):

- ``lfnet-convert`` into an OME-NGFF 0.5 pyramid (sharded, zstd, 2× means), against reading the source once;
- ``lfnet-synth gif=false`` on the pyramid, the whole volume in view (the default 8×8 grid at 256²) and a 4× zoom
  (``camera.fov_deg=7.5``): the command to its files, its peak, the level and region chosen and the bytes read;
- ``volume.level=auto`` against ``volume.level=0`` at ``psnr_size²`` views, on a pyramid written by ome-zarr-py as
  OME-NGFF 0.4 (y and x halved, z kept): the PSNR of the auto level's light field against level 0's.

With ``--procedural`` the pyramid is written straight from the phantom's formula, slab by slab (no source file:
how the 2048³ pyramid is made without a 16 GiB array), and the ome-zarr-py comparison is left out.

    python scripts/bench_ome_zarr.py --side 512 --out runs/bench_ome_zarr.json
    python scripts/bench_ome_zarr.py --side 2048 --procedural --out runs/bench_ome_zarr_2048.json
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


def write_procedural(out: str, side: int) -> None:
    """:class:`ProceduralCT` of ``side`` written as an OME-Zarr pyramid at ``out`` (with a progress bar)."""
    from lfnet.io.ome_zarr.write import write_ome_zarr

    write_ome_zarr(ProceduralCT(side), out, overwrite=True, progress=True)


def measure(params: dict, log=print) -> Measured:
    side, psnr_size = int(params["side"]), int(params["psnr_size"])
    work = Path(params.get("dir") or tempfile.mkdtemp(prefix="bench_ome_zarr_"))
    work.mkdir(parents=True, exist_ok=True)
    procedural = bool(params.get("procedural"))
    auto = fine = None
    psnr = read_s = None
    try:
        pyr = work / f"ct{side}.ome.zarr"
        log(f"ome_zarr: {side}³ int16{' (procedural, written slab by slab)' if procedural else ''}")
        if procedural:  # no source file: the pyramid written straight from the formula (the conversion's own cost)
            code = f"from lfnet.bench.entries.ome_zarr import write_procedural; write_procedural({str(pyr)!r}, {side})"
            conv = _timed([sys.executable, "-c", code], log)
        else:
            raw = work / f"ct{side}.npy"
            write_ct(raw, side)
            t0 = time.perf_counter()
            float(np.load(raw, mmap_mode="r").sum(dtype=np.float64))  # the source read once (a mapped file)
            read_s = time.perf_counter() - t0
            conv = _timed([str(_BIN / "lfnet-convert"), str(raw), str(pyr)], log)
        small = [] if params["camera"] is None else list(params["camera"])
        whole = _synth(pyr, work / "whole", small, log)
        zoom = _synth(pyr, work / "zoom", [*small, "camera.fov_deg=7.5"], log)
        if not procedural:  # (ome-zarr-py writes from an array in memory)
            v04 = work / f"ct{side}_v04.zarr"
            _omezarr_py(raw, v04)
            view = [f"camera.width={psnr_size}", f"camera.height={psnr_size}"]
            auto = _synth(v04, work / "auto", view, log)
            fine = _synth(v04, work / "fine", [*view, "volume.level=0"], log)
            with np.load(work / "auto" / "lightfield.npz") as a, np.load(work / "fine" / "lightfield.npz") as b:
                psnr = _psnr(a["lightfield"], b["lightfield"])
    finally:
        if not params.get("keep"):
            shutil.rmtree(work, ignore_errors=True)
    no_read = "procedural: no source file" if read_s is None else None
    no_psnr = "procedural: ome-zarr-py needs the array in memory" if auto is None else "identical light fields"
    figures = {
        "convert_s": figure(conv["wall_s"], "s"),
        "convert_peak_bytes": figure(conv["peak_bytes"], "bytes"),
        "read_source_once_s": figure(read_s, "s", reason=no_read),
        "convert_over_read": figure(
            None if read_s is None else conv["wall_s"] / max(read_s, 1e-9), "x", reason=no_read
        ),
        "whole_wall_s": figure(whole["wall_s"], "s"),
        "whole_peak_bytes": figure(whole["peak_bytes"], "bytes"),
        "whole_level": figure(whole["level"], ""),
        "whole_bytes_read": figure(whole["bytes_read"], "bytes"),
        "zoom_wall_s": figure(zoom["wall_s"], "s"),
        "zoom_peak_bytes": figure(zoom["peak_bytes"], "bytes"),
        "zoom_level": figure(zoom["level"], ""),
        "zoom_bytes_read": figure(zoom["bytes_read"], "bytes"),
        "auto_level": figure(None if auto is None else auto["level"], "", reason=None if auto else no_psnr),
        "psnr_auto_vs_level0_db": figure(psnr, "dB", reason=no_psnr if psnr is None else None),
    }
    targets = [target(figures, "psnr_auto_vs_level0_db", ">=", 40.0), target(figures, "whole_wall_s", "<=", 10.0),
               target(figures, "zoom_wall_s", "<=", 10.0),
               target(figures, "convert_peak_bytes", "<=", 2e9)]  # fmt: skip
    data = {"side": side, "convert": conv, "read_source_once_s": read_s, "whole": whole, "zoom": zoom,
            "auto": auto, "level0": fine, "psnr_auto_vs_level0_db": psnr, "cpu_count": os.cpu_count()}  # fmt: skip
    return Measured(data, figures, targets)


FULL = {"side": 512, "psnr_size": 128, "camera": None, "procedural": False, "dir": None, "keep": False}
SMOKE_CAMERA = ["camera.width=24", "camera.height=20", "camera.rows=3", "camera.cols=3"]

BENCHMARK = Benchmark(
    name="ome_zarr",
    purpose="OME-Zarr pyramids: conversion time and peak, the command on a pyramid (whole, 4x zoom), auto vs level 0",
    sweeps="one int16 CT-like volume (512³): lfnet-convert, lfnet-synth whole and zoomed, ome-zarr-py 0.4 auto/level 0",
    measure=measure,
    full=FULL,
    smoke={"side": 40, "psnr_size": 16, "camera": SMOKE_CAMERA, "procedural": False, "dir": None, "keep": False},
    script="scripts/bench_ome_zarr.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--side", type=int, default=FULL["side"])
    ap.add_argument("--psnr-size", type=int, default=FULL["psnr_size"])
    ap.add_argument("--procedural", action="store_true", help="write the pyramid from the formula, slab by slab "
                    "(no source file, no ome-zarr-py comparison): the 2048³ run")  # fmt: skip
    ap.add_argument("--dir", type=Path, default=None, help="work folder (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the work folder (the pyramid)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_ome_zarr.json"))
    args = ap.parse_args(argv)
    params = {"side": args.side, "psnr_size": args.psnr_size, "procedural": args.procedural,
              "dir": None if args.dir is None else str(args.dir), "keep": args.keep}  # fmt: skip
    run_to_file(BENCHMARK, params, args.out)
