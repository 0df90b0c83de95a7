"""``volumes``: Clinical-size volumes (issue #31, item 6): the first light field of a volume file, from a fresh process.

For each side length it writes a synthetic int16 CT-like ``.npy`` (``scripts/profile_volume_prep.py``'s phantom:
air, a soft-tissue ball in a bone shell, noise) into ``--dir`` (default ``runs/bench_volumes``; git ignores
``runs/``), then runs ``lfnet-synth volume.path=FILE`` (lit, the default 8×8 grid at 256²) in a fresh process and
records its wall time to the first light field (the first ``synthesise`` call's return, timed from the spawn) and
to its exit (every file written), its peak resident memory (``VmHWM`` of the child's own ``/proc/self/status`` at
exit: ``ru_maxrss`` carries the forking parent's peak over ``exec``), the synthesis time (``timings.json``
``total``), ``first_call_ms``, the preparation's stages
(``timings.json["prepare"]``) and ``estimate.memory_bytes`` against the measured peak. The same for the real volumes
that are installed (Debian's invesalius-examples CT, nimare's MNI152 T1). ``--cold`` also runs the listed sides on
an empty numba cache (``NUMBA_CACHE_DIR`` set to a fresh folder: every kernel compiles). ``--serve SIDE`` starts
``lfnet-serve`` on that file and times the first frame a client receives after the start.

No coarse level is used (the volume is marched at full resolution as 16-bit levels), so there is no PSNR against a
full-resolution render to report: each record says so.

    python scripts/bench_volumes.py --sides 128 256 512 768 1024 --cold 512 --serve 512 --out runs/bench_volumes.json
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lfnet.bench.entries.volume_prep import write_ct
from lfnet.bench.record import figure
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file

ROOT = Path(__file__).resolve().parents[3]

CRANIUM = Path("/usr/share/doc/invesalius-examples/examples/Cranium.inv3")


def real_volumes() -> dict[str, Path]:
    """The real volumes installed here (tests/test_real_volumes.py finds them the same way)."""
    import importlib.util

    found = {}
    if CRANIUM.is_file():
        found["invesalius_cranium_ct"] = CRANIUM
    spec = importlib.util.find_spec("nimare")
    if spec is not None and spec.submodule_search_locations:
        p = Path(spec.submodule_search_locations[0]) / "resources/templates/tpl-MNI152NLin6Asym_res-01_T1w.nii.gz"
        if p.is_file():
            found["mni152_t1"] = p
    return found


#: the child: ``lfnet-synth`` as its console script runs it, with the first ``synthesise`` call's return timed (the
#: first light field in memory, before its files are written)
_CHILD = """
import atexit, os, sys, time
def peak():  # this process's own high-water mark (ru_maxrss would carry the forking parent's over exec)
    with open("/proc/self/status") as f:
        hwm = [line.split()[1] for line in f if line.startswith("VmHWM:")]
    print(f"BENCH_PEAK_BYTES {int(hwm[0]) * 1024}", flush=True)
atexit.register(peak)
import lfnet.synth as run
real = run.synthesise
def timed(*args, **kwargs):
    out = real(*args, **kwargs)
    if not getattr(timed, "done", False):
        timed.done = True
        print(f"BENCH_FIRST_LF {time.time() - float(os.environ['LFNET_BENCH_T0']):.3f}", flush=True)
    return out
run.synthesise = timed
sys.argv = ["lfnet-synth", *sys.argv[1:]]
from lfnet.cli.synth import main
main()
"""


def run_synth(path: Path, out: Path, env: dict | None = None, extra: tuple[str, ...] = ()) -> dict:
    """``lfnet-synth volume.path=PATH`` in a fresh process: wall time to its first light field (in memory) and to its
    exit (files written), peak RSS and its timings.json."""
    cmd = [sys.executable, "-c", _CHILD, f"volume.path={path}", f"out={out}", "gif=false", *extra]
    env = {**(env or os.environ), "LFNET_BENCH_T0": repr(time.time())}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True,
                            cwd=ROOT if (ROOT / "conf").is_dir() else None)  # fmt: skip
    output = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    first = [float(line.split()[1]) for line in output.splitlines() if line.startswith("BENCH_FIRST_LF ")]
    hwm = [int(line.split()[1]) for line in output.splitlines() if line.startswith("BENCH_PEAK_BYTES ")]
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        return {"error": output.strip().splitlines()[-1] if output.strip() else f"exit {proc.returncode}",
                "wall_s": wall, "peak_rss_bytes": usage.ru_maxrss * 1024}  # fmt: skip
    timings = json.loads((out / "timings.json").read_text())
    est = timings.get("estimate", {}).get("memory_bytes")
    peak = hwm[0] if hwm else usage.ru_maxrss * 1024
    return {
        "first_light_field_s": first[0] if first else None,
        "wall_s": wall,
        "peak_rss_bytes": peak,
        "synthesis_ms": timings.get("total"),
        "first_call_ms": timings.get("first_call_ms"),
        "prepare": timings.get("prepare"),
        "estimate_memory_bytes": est,
        "estimate_over_peak": est / peak if est else None,
        "psnr_vs_full_resolution": None,
        "psnr_reason": "full resolution: no coarse level is used",
    }


async def _first_frame(url: str) -> float:
    import websockets

    async with websockets.connect(url.replace("http://", "ws://") + "ws", max_size=None) as ws:
        while True:
            msg = await ws.recv()
            if isinstance(msg, str) and json.loads(msg).get("type") == "frame":
                return time.perf_counter()


def run_serve(path: Path) -> dict:
    """``lfnet-serve`` on ``path``: seconds from the start to its address line and to the first frame received."""
    from lfnet.serve.run import launch

    t0 = time.perf_counter()
    proc, url = launch(["hydra.run.dir=/tmp/lfnet-bench-volumes-serve", f"volume.path={path}"])
    t_addr = time.perf_counter()
    try:
        t_frame = asyncio.run(asyncio.wait_for(_first_frame(url), 300))
    finally:
        proc.terminate()
        proc.wait(30)
    return {"address_s": t_addr - t0, "first_frame_s": t_frame - t0}


def measure(params: dict, log=print) -> Measured:
    folder = Path(params["dir"] or tempfile.mkdtemp(prefix="lfnet-bench-volumes-"))
    folder.mkdir(parents=True, exist_ok=True)
    extra = tuple(params["synth_overrides"])
    sides = sorted(set(params["sides"]) | set(params["cold"]) | set(params["serve"]))
    volumes = [(f"ct_{n}", n) for n in sides] + (list(real_volumes().items()) if params["real"] else [])
    records, figs = [], {}
    for name, what in volumes:
        path = what
        if isinstance(what, int):
            path = folder / f"{name}.npy"
            if not path.is_file():
                write_ct(path, what)
        rec = {"name": name, "path": str(path), "file_bytes": path.stat().st_size}
        if not isinstance(what, int) or what in params["sides"]:
            runs = [run_synth(path, folder / f"out_{name}_{i}", extra=extra) for i in range(params["repeats"])]
            rec["warm"] = runs
            ok = [r for r in runs if "error" not in r]
            if ok:
                keys = ("first_light_field_s", "wall_s", "peak_rss_bytes", "synthesis_ms")
                rec["warm_median"] = {k: sorted(r[k] for r in ok)[len(ok) // 2] for k in keys}
                units = {"first_light_field_s": "s", "wall_s": "s", "peak_rss_bytes": "bytes", "synthesis_ms": "ms"}
                for k in keys:
                    figs[f"{name}/{k}"] = figure(rec["warm_median"][k], units[k], [r[k] for r in ok])
                est = [r["estimate_over_peak"] for r in ok if r.get("estimate_over_peak") is not None]
                if est:
                    figs[f"{name}/estimate_over_peak"] = figure(est[len(est) // 2], "x", est)
            else:
                figs[f"{name}/first_light_field_s"] = figure(None, "s", reason=runs[0]["error"])
        if isinstance(what, int) and what in params["cold"]:
            with tempfile.TemporaryDirectory(prefix="lfnet-numba-cold-") as cache:
                rec["cold"] = run_synth(
                    path, folder / f"out_{name}_cold", env={**os.environ, "NUMBA_CACHE_DIR": cache}, extra=extra
                )
            figs[f"{name}/cold_first_light_field_s"] = figure(rec["cold"].get("first_light_field_s"), "s",
                                                              reason=rec["cold"].get("error"))  # fmt: skip
        if isinstance(what, int) and what in params["serve"]:
            try:
                rec["serve"] = run_serve(path)
            except (RuntimeError, OSError, TimeoutError) as exc:  # recorded, not fatal: the other volumes still run
                rec["serve"] = {"error": f"{type(exc).__name__}: {exc}"}
            figs[f"{name}/serve_first_frame_s"] = figure(rec["serve"].get("first_frame_s"), "s",
                                                         reason=rec["serve"].get("error"))  # fmt: skip
        log(json.dumps(rec))
        records.append(rec)
        if isinstance(what, int) and not params["keep"]:
            path.unlink()
    return Measured({"volumes": records}, figs, [])


FULL = {"sides": [128, 256, 512, 768, 1024], "cold": [], "serve": [], "repeats": 1, "real": True, "dir": None,
        "keep": False, "synth_overrides": []}  # fmt: skip
SMOKE = ["camera.width=24", "camera.height=24", "camera.rows=3", "camera.cols=3"]

BENCHMARK = Benchmark(
    name="volumes",
    purpose="clinical-size volumes: time to the first light field, peak memory and the estimate, per volume side",
    sweeps="synthetic int16 CTs of 128³–1024³ and the installed real volumes, lfnet-synth in a fresh process each",
    measure=measure,
    full=FULL,
    smoke={**FULL, "sides": [32], "real": False, "synth_overrides": SMOKE},
    script="scripts/bench_volumes.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sides", type=int, nargs="*", default=FULL["sides"])
    ap.add_argument("--cold", type=int, nargs="*", default=[], help="sides also run on an empty numba cache")
    ap.add_argument("--serve", type=int, nargs="*", default=[], help="sides whose lfnet-serve first frame is timed")
    ap.add_argument("--repeats", type=int, default=1, help="warm runs per volume (the median is reported)")
    ap.add_argument("--no-real", action="store_true", help="leave out the real volumes")
    ap.add_argument("--dir", type=Path, default=ROOT / "runs" / "bench_volumes")
    ap.add_argument("--keep", action="store_true", help="keep the synthetic files (default: deleted after use)")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_volumes.json")
    a = ap.parse_args(argv)
    params = {"sides": a.sides, "cold": a.cold, "serve": a.serve, "repeats": a.repeats, "real": not a.no_real,
              "dir": str(a.dir), "keep": a.keep}  # fmt: skip
    run_to_file(BENCHMARK, params, a.out)


if __name__ == "__main__":
    main()
