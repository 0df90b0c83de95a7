"""Issue #31, item 2: the two ways to light a compact volume without a float32 gradient volume, measured against it.

For one int16 CT-like ``.npy`` (``scripts/profile_volume_prep.py``'s phantom), the lit reference view (``ct_bone``,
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
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))


def _psnr(a: np.ndarray, b: np.ndarray) -> float | None:
    mse = float(np.mean((a.astype(np.float64) - b) ** 2))
    return None if mse == 0 else 10 * np.log10(1.0 / mse)


def main() -> None:
    from profile_volume_prep import write_ct

    from lfnet.camera import LightFieldCamera
    from lfnet.render.numba_marcher import march_numba
    from lfnet.render.prepare import prepare
    from lfnet.render.settings import RenderSettings, Shading
    from lfnet.render.shading import gradient_volume
    from lfnet.transfer import TransferFunction
    from lfnet.volume import load_volume

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--side", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=Path("runs/bench_gradient_store.json"))
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory(prefix="lfnet-grad-")
    path = Path(tmp.name) / f"ct_{args.side}.npy"
    write_ct(path, args.side)
    vol = load_volume(path, compact=True)
    tf = TransferFunction.preset("ct_bone")
    cam = LightFieldCamera.looking_at_volume(distance=1.9, rows=8, cols=8, width=256, height=256)
    settings = RenderSettings(shading=Shading())
    ref = [cam.reference_view]
    base = prepare(vol, tf, settings)
    t0 = time.perf_counter()
    dense = gradient_volume(torch.from_numpy(vol.store.floats()), vol.voxel_size_world, "sobel")
    dense_ms = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    top = float(np.abs(dense).max()) or 1.0
    q16 = np.empty(dense.shape, np.int16)
    for c in range(3):  # (a slab pass when built for real; here the float volume exists already)
        q16[c] = np.rint(dense[c] * (32767 / top)).astype(np.int16)
    quant_ms = 1e3 * (time.perf_counter() - t0) + dense_ms
    variants = {
        "stored_float32": (dataclasses.replace(base, gradient=dense, gradient_at_sample=None), dense.nbytes, dense_ms),
        "at_sample": (base, 0, 0.0),
        "stored_int16": (dataclasses.replace(base, gradient=q16, gradient_at_sample=None), q16.nbytes, quant_ms),
    }
    del dense
    rows, first = {}, None
    for name, (inputs, nbytes, prep_ms) in variants.items():
        march_numba(inputs, cam, ref, settings, heuristics=("two_layer",))  # compiles (once per variant)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            out = march_numba(inputs, cam, ref, settings, heuristics=("two_layer",))
            times.append(1e3 * (time.perf_counter() - t0))
        img = out.rgb[0]
        first = img if first is None else first
        rows[name] = {"cast_ms_median": float(np.median(times)), "cast_ms": times, "gradient_bytes": int(nbytes),
                      "prepare_ms": prep_ms, "psnr_vs_stored_float32": _psnr(img, first)}  # fmt: skip
        print(name, json.dumps(rows[name]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"side": args.side, "variants": rows}, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
