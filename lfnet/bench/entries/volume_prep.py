"""``volume_prep``: where the time and memory go before the first light field of a large volume (issue #31,
item 1: measured before anything changes).

For each side length it writes a synthetic int16 CT-like ``.npy`` (air at −1000 HU, a soft-tissue ball with a
bone shell, noise), then in one fresh Python process per size runs the stages a first ``lfnet-synth`` runs, in
order, and records each one's wall time and the process's peak resident memory during it (a sampler thread reads
``/proc/self/statm`` every 5 ms; ``ru_maxrss`` gives the whole process's peak):

``load_volume`` (read + intensity mapping to float32 [0, 1]), the marcher's float32 copy, the brick ranges behind
the occupancy grid, the Sobel gradient (lit rendering), the rest of ``prepare`` (TF tables, occupancy, distance
field) and the first reference cast (``render(views="reference")``, numba kernels warm from the cache).

    python scripts/profile_volume_prep.py --sizes 128 256 512 --out runs/profile_volume_prep.json

Each stage runs once (a first run is what is measured): its figure has no spread.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from lfnet.bench.record import figure
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file


def write_ct(path: Path, n: int, seed: int = 0) -> None:
    """A ``n³`` int16 CT-like volume written slab by slab (no full-size float temporaries)."""
    rng = np.random.default_rng(seed)
    out = np.lib.format.open_memmap(path, mode="w+", dtype=np.int16, shape=(n, n, n))
    c = (n - 1) / 2
    y, x = np.mgrid[0:n, 0:n].astype(np.float32)
    for z in range(n):
        r = np.sqrt((x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2) / (0.45 * n)
        slab = np.full((n, n), -1000.0, np.float32)
        slab[r < 1.0] = 40.0  # soft tissue
        slab[(r >= 0.9) & (r < 1.0)] = 900.0  # a bone shell
        slab += rng.normal(0.0, 20.0, (n, n)).astype(np.float32)
        out[z] = slab.astype(np.int16)
    out.flush()
    del out


class PeakRSS:
    """The process's resident memory, sampled in a thread; ``peak()`` since the last ``reset()``."""

    def __init__(self, interval: float = 0.005) -> None:
        self.page = os.sysconf("SC_PAGE_SIZE")
        self._peak = 0
        self._stop = False
        self._thread = threading.Thread(target=self._run, args=(interval,), daemon=True)
        self._thread.start()

    def rss(self) -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * self.page

    def _run(self, interval: float) -> None:
        while not self._stop:
            self._peak = max(self._peak, self.rss())
            time.sleep(interval)

    def reset(self) -> None:
        self._peak = self.rss()

    def peak(self) -> int:
        return max(self._peak, self.rss())


def child(path: str) -> dict:
    """The stages, in the order a first lfnet-synth runs them (this process only)."""
    import torch

    from lfnet.camera import LightFieldCamera
    from lfnet.render import RenderSettings, render
    from lfnet.render.prepare import brick_ranges, prepare
    from lfnet.render.settings import Shading
    from lfnet.render.shading import gradient_volume
    from lfnet.transfer import TransferFunction
    from lfnet.volume import load_volume

    mem = PeakRSS()
    stages = {}

    def stage(name, fn):
        mem.reset()
        t0 = time.perf_counter()
        out = fn()
        stages[name] = {"ms": 1e3 * (time.perf_counter() - t0), "peak_bytes": mem.peak(), "after_bytes": mem.rss()}
        return out

    stages["start"] = {"ms": 0.0, "peak_bytes": mem.rss(), "after_bytes": mem.rss()}
    vol = stage("load_volume", lambda: load_volume(path))
    data = stage("float32_copy", lambda: vol.data.detach().to("cpu", torch.float32).contiguous())
    stage("brick_ranges", lambda: brick_ranges(data, 8))
    stage("sobel_gradient", lambda: gradient_volume(data, vol.voxel_size_world, "sobel"))
    data = None  # the marcher's copy is prepare's own from here
    tf = TransferFunction.preset("ct_bone")
    settings = RenderSettings(shading=Shading())
    stage("prepare_all", lambda: prepare(vol, tf, settings))  # its own copy, bricks and gradient again, TF tables
    cam = LightFieldCamera.looking_at_volume(distance=1.9, rows=8, cols=8, width=256, height=256)
    stage("first_reference_cast", lambda: render(vol, tf, cam, views="reference", settings=settings))
    stage("second_reference_cast", lambda: render(vol, tf, cam, views="reference", settings=settings))
    return {"stages": stages, "ru_maxrss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
            "shape": list(vol.data.shape), "dtype_in_memory": str(vol.data.dtype)}  # fmt: skip


def measure(params: dict, log=print) -> Measured:
    runs, figs = [], {}
    with tempfile.TemporaryDirectory(prefix="lfnet-prep-") as tmp:
        for n in params["sizes"]:
            path = Path(tmp) / f"ct_{n}.npy"
            t0 = time.perf_counter()
            write_ct(path, n)
            log(f"[{n}³] wrote {path.stat().st_size / 1e6:.0f} MB in {time.perf_counter() - t0:.1f} s")
            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, "-m", __name__, "--child", str(path)], capture_output=True,
                                 text=True, check=True)  # fmt: skip
            res = json.loads(out.stdout.strip().splitlines()[-1])
            res |= {"side": n, "file_bytes": path.stat().st_size, "process_s": time.perf_counter() - t0}
            for name, st in res["stages"].items():
                log(f"  {name:22s} {st['ms']:9.0f} ms  peak {st['peak_bytes'] / 1e9:6.2f} GB  after "
                    f"{st['after_bytes'] / 1e9:6.2f} GB")  # fmt: skip
                if name != "start":
                    figs[f"{n}/{name}_ms"] = figure(st["ms"], "ms")
                    figs[f"{n}/{name}_peak_bytes"] = figure(st["peak_bytes"], "bytes")
            figs[f"{n}/process_peak_bytes"] = figure(res["ru_maxrss_bytes"], "bytes")
            figs[f"{n}/process_s"] = figure(res["process_s"], "s")
            log(f"  process peak (ru_maxrss) {res['ru_maxrss_bytes'] / 1e9:.2f} GB, wall {res['process_s']:.1f} s")
            runs.append(res)
    return Measured({"runs": runs}, figs, [])


def table(record: dict) -> str:
    """Per stage and side: ms / peak GB (the table of docs/benchmarks.md, "Clinical-size volumes")."""
    runs = record["runs"]
    lines = ["| stage | " + " | ".join(f"{r['side']}³ ({r['file_bytes'] / 1e6:.0f} MB) ms / peak GB" for r in runs)
             + " |", "|---|" + "---:|" * len(runs)]  # fmt: skip
    for stage in (s for s in runs[0]["stages"] if s != "start"):
        cells = [f"{r['stages'][stage]['ms']:,.0f} / {r['stages'][stage]['peak_bytes'] / 1e9:.2f}" for r in runs]
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    lines.append("| process peak (ru_maxrss), GB | " + " | ".join(f"{r['ru_maxrss_bytes'] / 1e9:.2f}" for r in runs)
                 + " |")  # fmt: skip
    return "\n".join(lines)


FULL = {"sizes": [128, 256, 512]}

BENCHMARK = Benchmark(
    name="volume_prep",
    purpose="time and peak memory of each preparation stage before a large volume's first light field",
    sweeps="synthetic int16 CT-like volumes of 128³, 256³, 512³ (ct_bone, lit), one fresh process each",
    measure=measure,
    full=FULL,
    smoke={"sizes": [32]},
    tables=lambda record: {"stages": table(record)},
    script="scripts/profile_volume_prep.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=FULL["sizes"])
    ap.add_argument("--out", type=Path, default=Path("profile_volume_prep.json"))
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child)))
        return
    run_to_file(BENCHMARK, {"sizes": args.sizes}, args.out)


if __name__ == "__main__":
    main()
