"""``gradient_store`` (issue #31, item 2): the two ways to light a compact volume without a float32 gradient volume,
measured against it.

For one int16 CT-like ``.npy`` (the ``volume_prep`` entry's phantom), the lit reference view (``ct_bone``,
256², pre-integrated, Sobel) is cast three ways, each timed (median of ``--repeats`` warm casts) and scored (PSNR of
the lit picture against the first):

- ``stored_float32``: today's float32 Sobel gradient volume (12 bytes a voxel), read trilinearly;
- ``at_sample``: the Sobel gradient computed at each lit sample from the uint16 levels (nothing stored);
- ``stored_int16``: the Sobel gradient volume quantised to int16 × 3 (6 bytes a voxel), read trilinearly.

    python scripts/bench_gradient_store.py --side 512 --out runs/bench_gradient_store.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

import numpy as np
import torch

from lfnet.bench.entries.volume_prep import write_ct
from lfnet.bench.record import figure
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.bench.timing import time_call
from lfnet.synthesis.timing import StageTimer


def _psnr(a: np.ndarray, b: np.ndarray) -> float | None:
    mse = float(np.mean((a.astype(np.float64) - b) ** 2))
    return None if mse == 0 else 10 * np.log10(1.0 / mse)


def measure(params: dict, log=print) -> Measured:
    from lfnet.camera import LightFieldCamera
    from lfnet.render.numba_marcher import march_numba
    from lfnet.render.prepare import prepare
    from lfnet.render.settings import RenderSettings, Shading
    from lfnet.render.shading import gradient_volume
    from lfnet.transfer import TransferFunction
    from lfnet.volume import load_volume

    side, repeats = params["side"], params["repeats"]
    tmp = tempfile.TemporaryDirectory(prefix="lfnet-grad-")
    path = Path(tmp.name) / f"ct_{side}.npy"
    write_ct(path, side)
    vol = load_volume(path, compact=True)
    tf = TransferFunction.preset("ct_bone")
    cam = LightFieldCamera.looking_at_volume(distance=1.9, rows=8, cols=8, width=params["size"],
                                             height=params["size"])  # fmt: skip
    settings = RenderSettings(shading=Shading())
    ref = [cam.reference_view]
    base = prepare(vol, tf, settings)
    clock = StageTimer(None).clock  # one call each: the preparation is done once
    dense, dense_ms = clock(lambda: gradient_volume(torch.from_numpy(vol.store.floats()), vol.voxel_size_world,
                                                    "sobel"))  # fmt: skip

    def quantise(dense=dense):
        top = float(np.abs(dense).max()) or 1.0
        q = np.empty(dense.shape, np.int16)
        for c in range(3):  # (a slab pass when built for real; here the float volume exists already)
            q[c] = np.rint(dense[c] * (32767 / top)).astype(np.int16)
        return q

    q16, q_ms = clock(quantise)
    quant_ms = q_ms + dense_ms
    variants = {
        "stored_float32": (dataclasses.replace(base, gradient=dense, gradient_at_sample=None), dense.nbytes, dense_ms),
        "at_sample": (base, 0, 0.0),
        "stored_int16": (dataclasses.replace(base, gradient=q16, gradient_at_sample=None), q16.nbytes, quant_ms),
    }
    del dense
    rows, first, figs = {}, None, {}
    for name, (inputs, nbytes, prep_ms) in variants.items():
        cast = lambda inputs=inputs: march_numba(inputs, cam, ref, settings, heuristics=("two_layer",))  # noqa: E731
        t = time_call(cast, repeats, warmup=1)  # the warm-up compiles (once per variant)
        img = cast().rgb[0]
        first = img if first is None else first
        rows[name] = {"cast_ms_median": t.median, "cast_ms": list(t.samples), "gradient_bytes": int(nbytes),
                      "prepare_ms": prep_ms, "psnr_vs_stored_float32": _psnr(img, first)}  # fmt: skip
        figs[f"{name}/cast_ms"] = figure(t, "ms")
        figs[f"{name}/gradient_bytes"] = figure(nbytes, "bytes")
        figs[f"{name}/prepare_ms"] = figure(prep_ms, "ms")
        if name != "stored_float32":
            figs[f"{name}/psnr_vs_stored_float32"] = figure(rows[name]["psnr_vs_stored_float32"], "dB",
                                                            reason="identical")  # fmt: skip
        log(f"{name} {json.dumps(rows[name])}")
    tmp.cleanup()
    return Measured({"side": side, "variants": rows}, figs, [])


def table(record: dict) -> str:
    """Per gradient store: bytes, time to build, the lit cast (median, min–max) and PSNR against float32."""
    lines = ["| gradient | bytes | to build (ms) | lit reference cast, ms (min–max) | PSNR vs stored float32 |",
             "|---|---:|---:|---:|---:|"]  # fmt: skip
    for name, v in record["variants"].items():
        p = v["psnr_vs_stored_float32"]
        psnr = "—" if name == "stored_float32" else ("identical" if p is None else f"{p:.1f} dB")
        lines.append(f"| {name} | {v['gradient_bytes']:,} | {v['prepare_ms']:.0f} | {v['cast_ms_median']:.0f} "
                     f"({min(v['cast_ms']):.0f}–{max(v['cast_ms']):.0f}) | {psnr} |")  # fmt: skip
    return "\n".join(lines)


FULL = {"side": 512, "size": 256, "repeats": 5}

BENCHMARK = Benchmark(
    name="gradient_store",
    purpose="lighting a compact volume without a float32 gradient volume: time, bytes and PSNR of three stores",
    sweeps="one int16 CT-like volume (512³), ct_bone, lit 256² reference view; float32, at-sample, int16 gradients",
    measure=measure,
    full=FULL,
    smoke={"side": 48, "size": 32, "repeats": 2},
    tables=lambda record: {"variants": table(record)},
    script="scripts/bench_gradient_store.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--side", type=int, default=FULL["side"])
    ap.add_argument("--repeats", type=int, default=FULL["repeats"])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_gradient_store.json"))
    args = ap.parse_args(argv)
    run_to_file(BENCHMARK, {"side": args.side, "repeats": args.repeats}, args.out)
