"""``preintegration``: pre-integration vs plain sampling vs jitter: quality against a fine reference, and time,
per scene and step.

One run, medians. For every scene, one 256² view (the reference view of ``conf/camera/default.yaml``: 1.9 from
the centre, 30° vertical FOV), shading off, black background, the numba CPU marcher with its defaults
(early termination at 0.99, empty-space skipping on 8³ bricks):

* the reference: plain sampling at ⅛ voxel without early termination (the issue's reference), and a
  "converged" one at 1/32 voxel (to show how far the ⅛-voxel reference itself is from the integral);
* at ½, 1 and 2 voxels: ``plain``, ``preint`` (pre-integrated), ``jitter`` (plain with jittered lattices)
  and ``preint_jitter``: PSNR and SSIM (``lfnet.metrics``) against both references, ms per view (median of
  ``--repeats`` rounds after a warm-up, one call of each method per round; the pre-integration table is built
  in the warm-up and cached, its build time is recorded apart), and samples evaluated per ray;
* VTK's ``vtkFixedPointVolumeRayCastMapper`` at the same steps (when vtk is installed), in a separate process
  asked scene by scene just before lfnet renders that scene, so both are timed in the same minute (the VM's
  speed drifts); only one of the two works at a time.

Scenes: an opaque textured sphere with a step boundary (64³, TF red at 0.35 → blue at 0.8, opaque from 0.35
on: the issue's scene), the head phantom with ``head_skin``, ``head_bone`` and three random TFs
(``TransferFunction.random(0…2)``, the kind data generation draws), the heart phantom with every ``heart_*``
preset, and the MNI152 T1 template shipped with nimare (``head_skin``) when it is installed.

Usage: ``python scripts/bench_preintegration.py --out bench_preintegration.json [--shape 128] [--size 256]``;
``--table FILE`` prints the markdown tables of ``docs/benchmarks.md`` from a result.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

import lfnet  # noqa: F401  first: sets passive OpenMP waiting before torch loads its thread pool
from lfnet.bench.record import figure, target
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.bench.scenes import phantom
from lfnet.bench.timing import time_interleaved
from lfnet.camera import LightFieldCamera
from lfnet.metrics import psnr, ssim
from lfnet.render import render
from lfnet.render.preintegration import preintegration_table
from lfnet.synthesis.timing import StageTimer
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume, load_volume

STEPS = (0.5, 1.0, 2.0)  # voxels
METHODS = {
    "plain": {"preintegrated": False},
    "preint": {"preintegrated": True},
    "jitter": {"preintegrated": False, "jitter": True},
    "preint_jitter": {"preintegrated": True, "jitter": True},
}
PLAIN = {"preintegrated": False}
MNI_T1 = "nimare/resources/templates/tpl-MNI152NLin6Asym_res-02_T1w.nii.gz"


# ---------------------------------------------------------------------------------------------- scenes
def sphere_volume(n: int = 64) -> Volume:
    """A sphere of radius 0.38 (world) whose inside is a smooth texture in [0.35, 0.8] and outside 0: the
    value steps from 0 to the texture across one voxel."""
    z, y, x = np.meshgrid(*[np.linspace(-0.5, 0.5, n)] * 3, indexing="ij")
    r = np.sqrt(x**2 + y**2 + z**2)
    tex = 0.575 + 0.225 * np.sin(14 * x) * np.sin(14 * y + 1) * np.sin(14 * z + 2)
    return Volume(np.where(r < 0.38, tex, 0.0).astype(np.float32), name="sphere")


def sphere_tf() -> TransferFunction:
    """Transparent below 0.35, opaque (α = 1 per voxel) above; colour red at 0.35 → blue at 0.8."""
    return TransferFunction.from_points(
        [0.0, 0.35, 0.35, 0.8, 1.0],
        [(1, 0, 0, 0), (1, 0, 0, 0), (1, 0, 0, 1), (0, 0, 1, 1), (0, 0, 1, 1)],
        name="sphere_red_blue",
    )


def mni_path() -> Path | None:
    for p in map(Path, sys.path):
        if (p / MNI_T1).exists():
            return p / MNI_T1
    return None


def scenes(shape: int) -> list[tuple[str, callable, callable]]:
    """``(name, volume factory, tf factory)``; factories so the VTK worker can rebuild them."""

    def head(seed, shape):
        return phantom("head", shape, seed)

    def heart(seed, shape):
        return phantom("heart", shape, seed)

    out = [("sphere 64³", sphere_volume, sphere_tf)]
    for preset in ("head_skin", "head_bone"):
        out.append((f"head {shape}³ {preset}", lambda: head(seed=0, shape=(shape,) * 3),
                    lambda p=preset: TransferFunction.preset(p)))  # fmt: skip
    for seed in range(3):  # the kind of TF data generation draws (tent-shaped peaks)
        out.append((f"head {shape}³ random_{seed}", lambda: head(seed=0, shape=(shape,) * 3),
                    lambda s=seed: TransferFunction.random(s)))  # fmt: skip
    for preset in [p for p in TransferFunction.presets() if p.startswith("heart")]:
        hs = (int(round(shape * 0.75)), shape, shape)
        out.append((f"heart {hs[0]}×{shape}² {preset}", lambda hs=hs: heart(seed=0, shape=hs),
                    lambda p=preset: TransferFunction.preset(p)))  # fmt: skip
    path = mni_path()
    if path is not None:
        out.append(
            ("MNI152 T1 2 mm head_skin", lambda: load_volume(path), lambda: TransferFunction.preset("head_skin"))
        )
    return out


def camera(size: int) -> LightFieldCamera:
    return LightFieldCamera.looking_at_volume(distance=1.9, rows=1, cols=1, width=size, height=size, fov_deg=30.0)


# ---------------------------------------------------------------------------------------------- VTK
def _vtk_worker(shape: int, size: int, repeats: int, requests, replies) -> None:
    """In a fresh process: on request ``i``, VTK's view of scene ``i`` at every step (uint16 images, median ms
    of ``repeats`` renders after VTK's own warm-up); ``None`` ends it."""
    try:
        from lfnet.peer.vtk_renderer import render_vtk
    except ImportError as exc:
        replies.put({"error": str(exc)})
        return
    replies.put({"ready": True})
    cam = camera(size)
    todo = scenes(shape)
    vols: dict = {}
    while (i := requests.get()) is not None:
        name, make_vol, make_tf = todo[i]
        vol = vols[name.split()[0]] = vols.get(name.split()[0]) or make_vol()
        tf = make_tf()
        out = {}
        for sv in STEPS:
            try:
                ms = []
                for _ in range(max(1, repeats)):
                    r = render_vtk(vol, tf, cam, views="reference", step=sv * vol.unit_distance)
                    ms.append(r.ms_per_view)
                rgb = (r.rgb.clamp(0, 1) * 65535).round().to(torch.int32).numpy().astype(np.uint16)
                out[sv] = {"ms": statistics.median(ms), "ms_min": min(ms), "rgb16": rgb, "version": r.vtk_version,
                           "threads": r.threads}  # fmt: skip
            except Exception as exc:  # reported per scene, not raised
                out[sv] = {"error": f"{type(exc).__name__}: {exc}"}
        replies.put(out)


class VtkPeer:
    """VTK in a separate (spawned) process, asked scene by scene so that its timings and lfnet's are taken
    minutes apart at most; lfnet is idle (passive OpenMP waiting) while VTK renders, and vice versa."""

    def __init__(self, shape: int, size: int, repeats: int, timeout_s: float = 600):
        ctx = mp.get_context("spawn")
        self.requests, self.replies = ctx.Queue(), ctx.Queue()
        self.proc = ctx.Process(target=_vtk_worker, args=(shape, size, repeats, self.requests, self.replies))
        self.proc.start()
        self.timeout_s = timeout_s
        first = self._get()
        self.error = first.get("error")

    def _get(self) -> dict:
        try:
            return self.replies.get(timeout=self.timeout_s)
        except Exception as exc:
            return {"error": f"VTK worker gave no result ({type(exc).__name__})"}

    def scene(self, i: int) -> dict:
        if self.error:
            return {}
        self.requests.put(i)
        out = self._get()
        if "error" in out:
            self.error = out["error"]
            return {}
        return out

    def close(self) -> None:
        if self.proc.is_alive():
            self.requests.put(None)
        self.proc.join(timeout=30)


# ---------------------------------------------------------------------------------------------- lfnet
def quality(img: torch.Tensor, ref: torch.Tensor) -> tuple[float, float]:
    return float(psnr(img, ref)), float(ssim(img, ref))


def bench_scene(name, vol, tf, cam, repeats: int, vtk: dict, log=print) -> dict:
    u = vol.unit_distance
    clock = StageTimer(None).clock
    ref, t_ref = clock(lambda: render(vol, tf, cam, views="reference", step=u / 8, early_termination=None, **PLAIN))
    conv = render(vol, tf, cam, views="reference", step=u / 32, early_termination=None, **PLAIN)
    row = {
        "shape": list(vol.shape),
        "tf": tf.name,
        "reference_ms": t_ref,
        "coverage": float((ref.alpha > 0.5).float().mean()),
        "reference_vs_converged": quality(ref.rgb, conv.rgb),
        "steps": {},
    }
    for sv in STEPS:
        step = sv * u
        entry = {}
        for method, kw in METHODS.items():
            res = render(vol, tf, cam, views="reference", step=step, **kw)  # warm-up (builds the table)
            p, s = quality(res.rgb, ref.rgb)
            pc, sc = quality(res.rgb, conv.rgb)
            entry[method] = {"psnr": p, "ssim": s, "psnr_converged": pc, "ssim_converged": sc,
                             "samples_per_ray": res.samples}  # fmt: skip
            if kw.get("preintegrated"):
                build = lambda step=step: preintegration_table.__wrapped__(tf, step / u, 256)  # noqa: E731
                entry[method]["table_build_ms"] = clock(build)[1]
        # timed interleaved (one call of each method per round), so that the machine's drift hits all alike
        times = time_interleaved({m: (lambda kw=kw, step=step: render(vol, tf, cam, views="reference", step=step, **kw))
                                  for m, kw in METHODS.items()}, repeats, warmup=0)  # fmt: skip
        for method in METHODS:
            entry[method]["ms"], entry[method]["ms_min"] = times[method].median, times[method].min
            entry[method]["ms_max"] = times[method].max
        v = vtk.get(sv)
        if v and "rgb16" in v:
            img = torch.from_numpy(v["rgb16"].astype(np.float32) / 65535.0)
            p, s = quality(img, ref.rgb)
            pc, sc = quality(img, conv.rgb)
            entry["vtk"] = {"psnr": p, "ssim": s, "psnr_converged": pc, "ssim_converged": sc, "ms": v["ms"],
                            "ms_min": v["ms_min"]}  # fmt: skip
        elif v:
            entry["vtk"] = {"error": v.get("error")}
        row["steps"][str(sv)] = entry
        log(f"  {name} {sv} voxel: " + ", ".join(f"{m} {e['psnr']:.1f} dB {e['ms']:.0f} ms"
                                                 for m, e in entry.items() if "psnr" in e))  # fmt: skip
    return row


def targets(rows: dict) -> dict:
    """The issue's targets, evaluated on this run."""
    out = {}
    sph = rows.get("sphere 64³")
    if sph:
        out["sphere_preint_half_voxel_psnr"] = sph["steps"]["0.5"]["preint"]["psnr"]
        out["sphere_preint_half_voxel_ge_35dB"] = out["sphere_preint_half_voxel_psnr"] >= 35.0
        out["sphere_preint_2_voxels_psnr"] = sph["steps"]["2.0"]["preint"]["psnr"]
        out["sphere_preint_2_voxels_ge_30dB"] = out["sphere_preint_2_voxels_psnr"] >= 30.0
    out["preint_2_voxels_ge_plain_half_voxel"] = {
        n: r["steps"]["2.0"]["preint"]["psnr"] >= r["steps"]["0.5"]["plain"]["psnr"] for n, r in rows.items()
    }
    # times: medians ("ms"), and the fastest round ("ms_min"), which a shared machine disturbs least
    for key, suffix in (("ms", ""), ("ms_min", "_min")):
        ratios = {}
        for n, r in rows.items():
            for sv, e in r["steps"].items():
                pl, pr = e["plain"], e["preint"]
                if pl["samples_per_ray"] and pr["samples_per_ray"]:
                    ratios[f"{n} @ {sv}"] = (pr[key] / pr["samples_per_ray"]) / (pl[key] / pl["samples_per_ray"])
        out["per_sample_cost_ratio" + suffix] = ratios
        out["per_sample_cost_median" + suffix] = statistics.median(ratios.values()) if ratios else None
        # equal quality: for each VTK point, the fastest lfnet configuration at least as close to the reference
        vs_vtk = {}
        for n, r in rows.items():
            cands = [(e[m][key], m, sv, e[m]["psnr"]) for sv, e in r["steps"].items() for m in METHODS]
            for sv, e in r["steps"].items():
                v = e.get("vtk")
                if not v or "psnr" not in v:
                    continue
                ok = sorted(c for c in cands if c[3] >= v["psnr"])
                if ok:
                    ms, m, s2, p = ok[0]
                    vs_vtk[f"{n} @ {sv}"] = {"vtk_ms": v[key], "vtk_psnr": v["psnr"], "lfnet": f"{m} @ {s2}",
                                             "lfnet_ms": ms, "lfnet_psnr": p, "ratio": ms / v[key]}  # fmt: skip
                else:
                    vs_vtk[f"{n} @ {sv}"] = {"vtk_ms": v[key], "vtk_psnr": v["psnr"], "lfnet": None}
        out["equal_quality_vs_vtk" + suffix] = vs_vtk
    return out


def markdown(result: dict) -> str:
    """The tables of ``docs/benchmarks.md`` from a result written by this script."""
    lines = [
        "| scene | ⅛ ref vs 1/32 | step | plain | preint | jitter | preint+jitter | VTK |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, row in result["scenes"].items():
        for i, (sv, e) in enumerate(row["steps"].items()):
            cells = []
            for m in (*METHODS, "vtk"):
                v = e.get(m)
                cells.append(f"{v['psnr']:.1f} / {v['ssim']:.3f} / {v['ms']:.0f}" if v and "psnr" in v else "–")
            ref = f"{row['reference_vs_converged'][0]:.1f}" if i == 0 else ""
            lines.append(f"| {name if i == 0 else ''} | {ref} | {float(sv):g} | " + " | ".join(cells) + " |")
    t = result.get("targets_detail", result["targets"])  # a record holds them under targets_detail
    lines += ["", "| scene @ step | samples/ray plain → preint | per-sample cost preint / plain (median; fastest) |",
              "|---|---:|---:|"]  # fmt: skip
    for name, row in result["scenes"].items():
        for sv, e in row["steps"].items():
            pl, pr = e["plain"], e["preint"]
            key = f"{name} @ {sv}"
            ratio, rmin = t["per_sample_cost_ratio"].get(key), t.get("per_sample_cost_ratio_min", {}).get(key)
            lines.append(f"| {name} @ {float(sv):g} | {pl['samples_per_ray']:.1f} → {pr['samples_per_ray']:.1f} | "
                         f"{ratio:.2f}; {'–' if rmin is None else f'{rmin:.2f}'} |")  # fmt: skip
    lines += ["", "| VTK point | VTK dB / ms | fastest lfnet at ≥ that dB | its dB / ms | lfnet / VTK time "
              "| same with fastest rounds |", "|---|---:|---|---:|---:|---|"]  # fmt: skip
    fastest = t.get("equal_quality_vs_vtk_min", {})
    for k, v in t["equal_quality_vs_vtk"].items():
        f = fastest.get(k) or {}
        fcell = f"{f['lfnet']}: {f['ratio']:.2f}" if f.get("lfnet") else "–"
        if v.get("lfnet"):
            lines.append(f"| {k} | {v['vtk_psnr']:.1f} / {v['vtk_ms']:.0f} | {v['lfnet']} | "
                         f"{v['lfnet_psnr']:.1f} / {v['lfnet_ms']:.0f} | {v['ratio']:.2f} | {fcell} |")  # fmt: skip
        else:
            lines.append(f"| {k} | {v['vtk_psnr']:.1f} / {v['vtk_ms']:.0f} | none | – | – | – |")
    return "\n".join(lines)


def measure(params: dict, log=print) -> Measured:
    shape, size, repeats = params["shape"], params["size"], params["repeats"]
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    vtk_info: dict = {"available": False}
    peer = VtkPeer(shape, size, repeats) if params["vtk"] else None
    cam = camera(size)
    rows = {}
    vols: dict = {}
    only = params["only"]
    try:
        for i, (name, make_vol, make_tf) in enumerate(scenes(shape)):
            if only and not any(name.startswith(o) for o in only):
                continue
            vtk = peer.scene(i) if peer is not None else {}  # first VTK, then lfnet, scene by scene
            some = next((v for v in vtk.values() if "version" in v), None)
            if some:
                vtk_info = {"available": True, "version": some["version"], "threads": some["threads"]}
            vol = vols[name.split()[0]] = vols.get(name.split()[0]) or make_vol()
            rows[name] = bench_scene(name, vol, make_tf(), cam, repeats, vtk, log)
    finally:
        if peer is not None:
            peer.close()
            if peer.error:
                vtk_info["error"] = peer.error
    result = {
        "command": params.get("command") or "lfnet-bench run preintegration",
        "load_average_at_start": load_start,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "load_average": os.getloadavg(),
        },
        "size": size,
        "repeats": repeats,
        "steps_voxels": list(STEPS),
        "vtk": vtk_info,
        "real_volume": str(mni_path()) if mni_path() else "absent (nimare not installed)",
        "scenes": rows,
        "targets": targets(rows),
        "wall_s": time.perf_counter() - t_start,
    }
    return Measured(result, *_figures(result))


def _figures(result: dict) -> tuple[dict, list]:
    figs, tg = {}, []
    for name, row in result["scenes"].items():
        for sv, e in row["steps"].items():
            for m, v in e.items():
                if "psnr" not in v:
                    continue
                key = f"{name}/{float(sv):g}vox/{m}"
                figs[f"{key}/psnr"] = figure(v["psnr"], "dB")
                figs[f"{key}/ms"] = figure(v["ms"], "ms", bounds=[v["ms_min"], v.get("ms_max", v["ms"])])
        gain = row["steps"]["2.0"]["preint"]["psnr"] - row["steps"]["0.5"]["plain"]["psnr"]
        figs[f"{name}/preint_2vox_minus_plain_half_vox"] = figure(gain, "dB")
        tg.append(target(figs, f"{name}/preint_2vox_minus_plain_half_vox", ">=", 0.0))
    for key, bound in (("sphere 64³/0.5vox/preint/psnr", 35.0), ("sphere 64³/2vox/preint/psnr", 30.0)):
        if key in figs:
            tg.append(target(figs, key, ">=", bound))
    med = result["targets"].get("per_sample_cost_median")
    figs["per_sample_cost_ratio_median"] = figure(med, "x", reason="no scene with samples")
    return figs, tg


FULL = {"shape": 128, "size": 256, "repeats": 5, "vtk": True, "only": None, "command": None}

BENCHMARK = Benchmark(
    name="preintegration",
    purpose="pre-integration vs plain sampling vs jitter: quality against a fine reference, and time, per step",
    sweeps="sphere 64³, head 128³ (5 TFs), heart (every heart_* preset), MNI152 T1; ½, 1, 2 voxels; VTK beside",
    measure=measure,
    full=FULL,
    smoke={**FULL, "shape": 24, "size": 24, "repeats": 1, "vtk": False, "only": ["head 24³ head_skin"]},
    tables=lambda record: {"tables": markdown(record)},
    script="scripts/bench_preintegration.py",
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", help="JSON file to write")
    ap.add_argument("--shape", type=int, default=128, help="phantom edge in voxels (heart: 0.75× in depth)")
    ap.add_argument("--size", type=int, default=256, help="view width and height in pixels")
    ap.add_argument("--repeats", type=int, default=5, help="timed calls per configuration (median)")
    ap.add_argument("--no-vtk", action="store_true", help="skip VTK")
    ap.add_argument("--table", metavar="JSON", help="print the markdown tables of a result file and exit")
    args = ap.parse_args(argv)
    if args.table:
        print(markdown(json.loads(Path(args.table).read_text())))
        return 0
    if not args.out:
        ap.error("--out is required (or --table)")
    command = "python scripts/bench_preintegration.py " + " ".join(argv if argv is not None else sys.argv[1:])
    params = {"shape": args.shape, "size": args.size, "repeats": args.repeats, "vtk": not args.no_vtk}
    run_to_file(BENCHMARK, {**params, "command": command}, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
