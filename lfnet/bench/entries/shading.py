"""``shading``: lit pictures at coarse steps: shading on the surface vs today's, quality against a fine lit reference,
and time.

One run. Every scene is lit as ``lfnet-synth`` lights it (``Shading()``: headlight Blinn-Phong), one view (the
reference view of ``conf/camera/default.yaml``: 1.9 from the centre, 30° vertical FOV), black background, the
numba CPU marcher with its defaults (early termination 0.99, empty-space skipping, pre-integration). Methods:

* ``today``: the code before issue #22 (``--baseline DIR``, a tree of it; run in a subprocess, scene by scene just
  before the others, so both are timed in the same minute): a slab is shaded with the mean of the gradients at
  its two ends;
* ``centroid``: shaded at the centroid of the slab's absorption (``Shading(surface_steps=0, gradient="central")``);
* ``surface_central``: the same, moved onto the data's crossing by two regula-falsi steps, central differences;
* ``surface``: the default, ``Shading()``: on the surface, with the Sobel-type gradient;
* ``surface_jitter``: ``surface`` with ``jitter=true``.

For each scene and step (½, 1, 2 voxels): PSNR, SSIM, ST-LPIPS (``lfnet.metrics``; reported unavailable with the
reason when its weights are missing) against a 1/32-voxel lit reference without early termination (central
differences for the methods that use them, Sobel for the others; ``vs_central``: the Sobel methods against the
central reference too), ms per view (median of ``--repeats`` interleaved rounds after a warm-up), ``cpu_ms`` (the
same calls' process CPU time: with one thread it is the render's own work, which other jobs on a shared machine
disturb far less than the wall time) and, on the analytic sphere and torus, the normal error: three renders lit
only by a diffuse light along x, y and z (white, opaque surface) give ``|n_x|, |n_y|, |n_z|`` of the normal each
pixel was shaded with, compared with the analytic normal where the ray meets the surface (mean and 95th
percentile of the angle, degrees, over pixels whose ray meets it).

After warping (the jitter question): the light field synthesised from the reference view (two-layer heuristic)
with and without jitter, against views ray-cast lit at ⅛ voxel without early termination (corner and edge
views), PSNR and ST-LPIPS (mean over those views).

Usage: ``python scripts/bench_shading.py --out bench_shading.json --baseline DIR [--quick]``; ``--table FILE``
prints the markdown table of ``docs/benchmarks.md``; ``--crop FILE.png`` also writes the forehead crop (today /
after / reference at 2 voxels). ``--quick``: 128² views, the sphere and the head only, two repeats.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

import lfnet  # noqa: F401  first: sets passive OpenMP waiting before torch loads its thread pool
from lfnet.camera import LightFieldCamera
from lfnet.metrics import StLpipsMetric, psnr, ssim
from lfnet.render import Shading, render
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume, load_volume

if TYPE_CHECKING:
    from lfnet.bench.registry import Measured


def mni_path() -> Path | None:
    """nimare's MNI152 T1 when installed (:func:`lfnet.bench.entries.preintegration.mni_path`); ``None`` in the
    baseline worker, whose older tree has no ``lfnet.bench`` (this file runs there too: nothing of ``lfnet.bench``
    is imported at module level)."""
    try:
        from lfnet.bench.entries.preintegration import mni_path as find
    except ImportError:
        return None
    return find()


def _head(shape: int) -> Volume:
    """The head phantom through its Hydra target (as ``lfnet.bench.scenes.phantom``, which the baseline tree lacks)."""
    from lfnet.config.scene import build_volume

    return build_volume({"phantom": {"_target_": "data_gen.phantoms.head"}, "seed": 0, "shape": [shape] * 3})


STEPS = (0.5, 1.0, 2.0)  # voxels
REF_STEP = 1 / 32
LF_REF_STEP = 1 / 8


def new_methods() -> dict:
    """The methods of this tree (built on call: the baseline tree's ``Shading`` lacks the new fields)."""
    return {
        "centroid": {"shading": Shading(surface_steps=0, gradient="central")},
        "surface_central": {"shading": Shading(gradient="central")},
        "surface": {"shading": Shading()},
        "surface_jitter": {"shading": Shading(), "jitter": True},
    }


AXES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
LF_VIEWS = (0, 7, 56, 63, 3, 24)  # corners and edge midpoints of the 8×8 grid


# ---------------------------------------------------------------------------------------------- scenes
def _grid(n: int):
    return np.meshgrid(*[np.linspace(-0.5, 0.5, n)] * 3, indexing="ij")  # z, y, x (world, longest side 1)


SPHERE_R = 0.35
TORUS_R, TORUS_T = 0.28, 0.11  # major and tube radius, the ring in the x-y plane... turned to face the camera


def _ramp(sdf: np.ndarray, n: int) -> np.ndarray:
    """Value 0.5 on the surface, rising inwards by 0.5 per voxel (clipped to [0, 1]): a 2-voxel edge, as sharp as a
    voxelised (anti-aliased) object's, where central differences of trilinear data are off."""
    return np.clip(0.5 - sdf * (n - 1) * 0.5, 0.0, 1.0).astype(np.float32)


def sphere_sdf(x, y, z):
    return np.sqrt(x**2 + y**2 + z**2) - SPHERE_R


def torus_sdf(x, y, z):
    """A torus around the y axis tilted by 30° about x, so the camera on +z sees its hole and its side."""
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    yr, zr = c * y - s * z, s * y + c * z
    return np.sqrt((np.sqrt(x**2 + zr**2) - TORUS_R) ** 2 + yr**2) - TORUS_T


def analytic_volume(sdf, n: int, name: str) -> Volume:
    z, y, x = _grid(n)
    return Volume(_ramp(sdf(x, y, z), n), name=name)


def white_tf() -> TransferFunction:
    """White, transparent below 0.5 and opaque (α = 1 per voxel) from 0.5 on: the surface is the SDF's zero."""
    return TransferFunction.from_points([0.0, 0.5, 0.5, 1.0], [(1, 1, 1, 0), (1, 1, 1, 0), (1, 1, 1, 1), (1, 1, 1, 1)],
                                        name="white_surface")  # fmt: skip


def scenes(shape: int, quick: bool):
    """``(name, volume factory, tf factory, sdf or None)``."""
    out = [("sphere", lambda: analytic_volume(sphere_sdf, shape, "sphere"), white_tf, sphere_sdf)]
    if not quick:
        out.append(("torus", lambda: analytic_volume(torus_sdf, shape, "torus"), white_tf, torus_sdf))
    presets = ("head_skin",) if quick else ("head_skin", "head_bone")
    for p in presets:
        out.append((f"head {p}", lambda: _head(shape), lambda p=p: TransferFunction.preset(p), None))
    path = mni_path()
    if path is not None and not quick:
        out.append(("MNI152 T1 head_skin", lambda: load_volume(path), lambda: TransferFunction.preset("head_skin"),
                    None))  # fmt: skip
    return out


def camera(size: int, rows: int = 1) -> LightFieldCamera:
    return LightFieldCamera.looking_at_volume(distance=1.9, rows=rows, cols=rows, width=size, height=size,
                                              fov_deg=30.0, baseline=0.006)  # fmt: skip


def true_normals(sdf, cam: LightFieldCamera) -> tuple[np.ndarray, np.ndarray]:
    """Sphere-trace the analytic SDF along the reference view's rays: ``(normal [H, W, 3] (x, y, z), hit [H, W])``."""
    rays = cam.rays([cam.reference_view], dtype=torch.float64)
    o, d = rays.origins.numpy(), rays.directions.numpy()
    t = np.full(len(o), 1.0)
    for _ in range(400):
        p = o + t[:, None] * d
        t += np.maximum(sdf(p[:, 0], p[:, 1], p[:, 2]), 0.0)
    p = o + t[:, None] * d
    hit = np.abs(sdf(p[:, 0], p[:, 1], p[:, 2])) < 1e-4
    e = 1e-5
    g = np.stack([(sdf(*(p + e * np.eye(3)[i]).T) - sdf(*(p - e * np.eye(3)[i]).T)) / (2 * e) for i in range(3)], 1)
    n = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
    return n.reshape(cam.height, cam.width, 3), hit.reshape(cam.height, cam.width)


def normal_renders(vol, tf, cam, step, kw) -> np.ndarray:
    """``[3, H, W]``: the opacity-weighted ``|n · axis|`` each pixel was shaded with (diffuse light only)."""
    out, alpha = [], None
    sh = kw.get("shading") or Shading()
    keep = {f.name: getattr(sh, f.name) for f in dataclasses.fields(sh) if f.name in ("surface_steps", "gradient")}
    for axis in AXES:
        lit = Shading(ambient=0.0, diffuse=1.0, specular=0.0, light=axis, **keep)
        r = render(vol, tf, cam, views="reference", step=step, **{**kw, "shading": lit})
        out.append(r.rgb[0, 0].numpy())
        alpha = r.alpha[0, 0].numpy()
    return np.stack(out) / np.maximum(alpha, 1e-6)


def normal_error(est: np.ndarray, truth: np.ndarray, hit: np.ndarray) -> dict:
    n = np.abs(np.moveaxis(est, 0, -1))
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    cos = np.clip((n * np.abs(truth)).sum(-1), -1.0, 1.0)
    ang = np.degrees(np.arccos(cos))[hit]
    return {"mean_deg": float(ang.mean()), "p95_deg": float(np.percentile(ang, 95)), "pixels": int(hit.sum())}


# ---------------------------------------------------------------------------------------------- rendering
def _timer():
    """The suite's interleaved timer (:func:`lfnet.bench.timing.time_interleaved`); the baseline worker's older tree
    has no ``lfnet.bench``, so there the same rounds are timed here."""
    try:
        from lfnet.bench.timing import time_interleaved
    except ImportError:
        time_interleaved = None
    if time_interleaved is not None:

        def suite(fns, repeats):
            got = time_interleaved(fns, repeats, warmup=0, cpu=True)
            return {k: (list(t.samples), list(t.cpu_samples)) for k, t in got.items()}

        return suite

    def rounds(fns, repeats):
        out = {k: ([], []) for k in fns}
        for _ in range(max(1, repeats)):
            for k, f in fns.items():
                t0, c0 = time.perf_counter(), time.process_time()
                f()
                out[k][0].append(1e3 * (time.perf_counter() - t0))
                out[k][1].append(1e3 * (time.process_time() - c0))
        return out

    return rounds


def scene_renders(i: int, shape: int, size: int, repeats: int, methods: dict) -> dict:
    """Every method's image and times at every step, and (analytic scenes) its normal renders. Timed in rounds:
    one render of each method per round, so the machine's drift hits all alike."""
    _, make_vol, make_tf, sdf = scenes(shape, False)[i]
    vol, tf, cam = make_vol(), make_tf(), camera(size)
    out = {}
    timed = _timer()
    for sv in STEPS:
        step = sv * vol.unit_distance
        imgs = {m: render(vol, tf, cam, views="reference", step=step, **kw).rgb[0].numpy() for m, kw in methods.items()}
        fns = {m: (lambda kw=kw, step=step: render(vol, tf, cam, views="reference", step=step, **kw))
               for m, kw in methods.items()}  # fmt: skip
        times = timed(fns, repeats)
        for m in methods:
            out[(m, sv)] = {"rgb": imgs[m], "ms": times[m][0], "cpu_ms": times[m][1]}
            if sdf is not None:
                out[(m, sv)]["normals"] = normal_renders(vol, tf, cam, step, methods[m])
    return out


def _gradient_of(method: str) -> str:
    """The gradient estimator a method shades with (``today`` predates the choice: central differences)."""
    return "central" if method == "today" else new_methods()[method]["shading"].gradient


def _baseline_worker(shape: int, size: int, repeats: int) -> None:
    """In the baseline tree's interpreter: scene index on stdin → an ``.npz`` path on stdout."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_shading_"))
    for line in sys.stdin:
        i, quick = (int(x) for x in line.split())
        todo = scenes(shape, bool(quick))
        idx = [s[0] for s in scenes(shape, False)].index(todo[i][0])
        res = scene_renders(idx, shape, size, repeats, {"today": {"shading": Shading()}})
        arrays = {}
        for (_, sv), v in res.items():
            arrays[f"{sv}_rgb"] = v["rgb"]
            arrays[f"{sv}_ms"] = np.asarray(v["ms"])
            arrays[f"{sv}_cpu_ms"] = np.asarray(v["cpu_ms"])
            if "normals" in v:
                arrays[f"{sv}_normals"] = v["normals"]
        path = tmp / f"scene{i}.npz"
        np.savez(path, **arrays)
        print(path, flush=True)


class Baseline:
    """Today's code in its own interpreter (``PYTHONPATH=DIR``), asked scene by scene."""

    def __init__(self, tree: str, shape: int, size: int, repeats: int):
        env = {**os.environ, "PYTHONPATH": str(Path(tree).resolve())}
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--worker", "--shape", str(shape), "--size", str(size), "--repeats",
             str(repeats)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
        )  # fmt: skip

    def scene(self, i: int, quick: bool) -> dict:
        self.proc.stdin.write(f"{i} {int(quick)}\n")
        self.proc.stdin.flush()
        path = self.proc.stdout.readline().strip()
        if not path:
            raise RuntimeError("the baseline worker gave no result")
        z = np.load(path)
        out = {}
        for sv in STEPS:
            out[("today", sv)] = {"rgb": z[f"{sv}_rgb"], "ms": z[f"{sv}_ms"].tolist(),
                                  "cpu_ms": z[f"{sv}_cpu_ms"].tolist()}  # fmt: skip
            if f"{sv}_normals" in z:
                out[("today", sv)]["normals"] = z[f"{sv}_normals"]
        return out

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


# ---------------------------------------------------------------------------------------------- scoring
def scores(img: np.ndarray, ref: np.ndarray, st: StLpipsMetric) -> dict:
    a, b = torch.from_numpy(np.ascontiguousarray(img))[None], torch.from_numpy(np.ascontiguousarray(ref))[None]
    out = {"psnr": float(psnr(a, b)), "ssim": float(ssim(a, b))}
    if st.available:
        with torch.no_grad():
            out["st_lpips"] = float(st(a, b).mean())
    else:
        out["st_lpips"] = None
    return out


def after_warp(vol, tf, size: int, steps, views, st: StLpipsMetric) -> dict:
    """Jitter or not, after warping: the synthesised light field's ``views`` against lit ⅛-voxel ray casts."""
    from lfnet.render import RenderSettings
    from lfnet.synthesis.pipeline import synthesise

    cam = camera(size, rows=8)
    refs = render(vol, tf, cam, views=list(views), step=LF_REF_STEP * vol.unit_distance, early_termination=None,
                  shading=Shading()).rgb  # fmt: skip
    out = {}
    for sv in steps:
        for jitter in (False, True):
            st_ = RenderSettings(step=sv * vol.unit_distance, shading=Shading(), jitter=jitter)
            lf = synthesise(vol, tf, cam, settings=st_).lightfield[list(views)]
            per = [scores(lf[k].numpy(), refs[k].numpy(), st) for k in range(len(views))]
            out[f"{sv}_{'jitter' if jitter else 'fixed'}"] = {
                key: (None if per[0][key] is None else float(np.mean([p[key] for p in per]))) for key in per[0]
            }
    return out


def bench(args, log=print) -> dict:
    st = StLpipsMetric.create()
    todo = scenes(args.shape, args.quick)
    base = Baseline(args.baseline, args.shape, args.size, args.repeats) if args.baseline else None
    rows, crops = {}, {}
    try:
        for i, (name, make_vol, make_tf, sdf) in enumerate(todo):
            t_scene = time.perf_counter()
            res = base.scene(i, args.quick) if base else {}
            vol, tf, cam = make_vol(), make_tf(), camera(args.size)
            idx = [s[0] for s in scenes(args.shape, False)].index(name)
            res.update(scene_renders(idx, args.shape, args.size, args.repeats, new_methods()))
            refs = {}
            for grad in ("central", "sobel"):
                refs[grad] = render(vol, tf, cam, views="reference", step=REF_STEP * vol.unit_distance,
                                    early_termination=None, shading=Shading(gradient=grad)).rgb[0].numpy()  # fmt: skip
            truth = true_normals(sdf, cam) if sdf is not None else None
            row = {"shape": list(vol.shape), "tf": tf.name, "steps": {}}
            if truth is not None:
                row["reference_normal_error"] = {}
                for grad in ("central", "sobel"):
                    nr = normal_renders(vol, tf, cam, REF_STEP * vol.unit_distance,
                                        {"shading": Shading(gradient=grad), "early_termination": None})  # fmt: skip
                    row["reference_normal_error"][grad] = normal_error(nr, *truth)
            for sv in STEPS:
                entry = {}
                for (m, s2), v in res.items():
                    if s2 != sv:
                        continue
                    grad = _gradient_of(m)
                    e = scores(v["rgb"], refs[grad], st)
                    if grad != "central":
                        e["vs_central"] = scores(v["rgb"], refs["central"], st)
                    e["ms"] = statistics.median(v["ms"])
                    e["ms_min"], e["ms_max"] = min(v["ms"]), max(v["ms"])
                    e["cpu_ms"] = statistics.median(v["cpu_ms"])
                    if truth is not None and "normals" in v:
                        e["normal_error"] = normal_error(v["normals"], *truth)
                    entry[m] = e
                row["steps"][str(sv)] = entry
                log(f"  {name} {sv} voxel: " + ", ".join(f"{m} {e['psnr']:.1f} dB {e['ms']:.0f} ms"
                                                         for m, e in entry.items()))  # fmt: skip
            if name.startswith("head") and ("today", 2.0) in res:
                crops[name] = (res[("today", 2.0)]["rgb"], res[("surface", 2.0)]["rgb"], refs[_gradient_of("surface")])
            if name.startswith("head") and not args.no_warp:
                row["after_warp"] = after_warp(vol, tf, args.size, (1.0, 2.0) if not args.quick else (2.0,),
                                               LF_VIEWS if not args.quick else LF_VIEWS[:2], st)  # fmt: skip
            row["wall_s"] = time.perf_counter() - t_scene
            rows[name] = row
    finally:
        if base:
            base.close()
    return {"scenes": rows, "st_lpips": {"available": st.available, "reason": st.reason}, "_crops": crops}


def targets(rows: dict) -> dict:
    """The issue's targets on this run (``surface``, the default, against ``today`` at the same step)."""
    out = {}
    for scene, step, bound in (("head head_skin", "2.0", 44.0), ("head head_skin", "1.0", 46.0),
                               ("head head_bone", "2.0", 36.0)):  # fmt: skip
        r = rows.get(scene)
        if not r:
            continue
        e = r["steps"][step]
        key = f"{scene.split()[1]}_{step}"
        out[key] = {"psnr": e["surface"]["psnr"], "bound_db": bound, "met": e["surface"]["psnr"] >= bound}
        if "today" in e:
            ratio = e["surface"]["cpu_ms"] / e["today"]["cpu_ms"]
            out[key].update(today_psnr=e["today"]["psnr"], cpu_time_ratio=ratio, time_met=ratio <= 1.3,
                            wall_time_ratio=e["surface"]["ms"] / e["today"]["ms"],
                            wall_time_ratio_fastest=e["surface"]["ms_min"] / e["today"]["ms_min"])  # fmt: skip
    return out


def markdown(result: dict) -> str:
    methods = ("today", "centroid", "surface_central", "surface", "surface_jitter")
    lines = ["| scene | step | " + " | ".join(methods) + " |", "|---|---:|" + "---:|" * len(methods)]
    for name, row in result["scenes"].items():
        for i, (sv, e) in enumerate(row["steps"].items()):
            cells = []
            for m in methods:
                v = e.get(m)
                if not v:
                    cells.append("–")
                    continue
                lp = "–" if v.get("st_lpips") is None else f"{v['st_lpips']:.3f}"
                ne = f" / {v['normal_error']['mean_deg']:.2f}°" if "normal_error" in v else ""
                cells.append(f"{v['psnr']:.1f} / {v['ssim']:.3f} / {lp} / {v['cpu_ms']:.0f}{ne}")
            lines.append(f"| {name if i == 0 else ''} | {float(sv):g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def save_crop(crops: dict, path: Path) -> None:
    from PIL import Image

    rows = []
    for today, after, ref in crops.values():
        rows.append(np.concatenate([x.transpose(1, 2, 0)[:, :] for x in (today, after, ref)], axis=1))
    h = rows[0].shape[0]
    y0, y1, x0, x1 = int(0.12 * h), int(0.43 * h), int(0.3 * h), int(0.7 * h)
    strips = [np.concatenate([r[y0:y1, k * h + x0 : k * h + x1] for k in range(3)], axis=1) for r in rows]
    img = (np.clip(np.concatenate(strips, axis=0), 0, 1) * 255).astype(np.uint8)
    Image.fromarray(img).resize((img.shape[1] * 2, img.shape[0] * 2), Image.NEAREST).save(path)


def measure(params: dict, log=print) -> Measured:
    from lfnet.bench.registry import Measured

    args = argparse.Namespace(**params)
    if args.quick:
        args.size, args.repeats = min(args.size, 128), min(args.repeats, 2)
    t0 = time.perf_counter()
    load_start = os.getloadavg()
    res = bench(args, log)
    crops = res.pop("_crops")
    if args.crop and crops:
        save_crop(crops, Path(args.crop))
    result = {
        "command": args.command or "lfnet-bench run shading",
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "load_average_at_start": load_start,
            "load_average_at_end": os.getloadavg(),
        },
        "size": args.size,
        "repeats": args.repeats,
        "steps_voxels": list(STEPS),
        "reference_step_voxels": REF_STEP,
        "real_volume": str(mni_path()) if mni_path() else "absent (nimare not installed)",
        **res,
        "targets": targets(res["scenes"]),
        "wall_s": time.perf_counter() - t0,
    }
    return Measured(result, *_figures(result))


def _figures(result: dict) -> tuple[dict, list]:
    from lfnet.bench.record import figure, target

    figs, tg = {}, []
    for name, row in result["scenes"].items():
        for sv, e in row["steps"].items():
            for m, v in e.items():
                key = f"{name}/{float(sv):g}vox/{m}"
                figs[f"{key}/psnr"] = figure(v["psnr"], "dB")
                figs[f"{key}/ms"] = figure(v["ms"], "ms", bounds=[v["ms_min"], v.get("ms_max", v["ms"])])
                figs[f"{key}/cpu_ms"] = figure(v["cpu_ms"], "ms")
                if "normal_error" in v:
                    figs[f"{key}/normal_error_deg"] = figure(v["normal_error"]["mean_deg"], "deg")
    for key, t in result["targets"].items():
        scene, step = f"head {key.rsplit('_', 1)[0]}", key.rsplit("_", 1)[1]
        name = f"{scene}/{float(step):g}vox/surface/psnr"
        tg.append(target(figs, name, ">=", t["bound_db"]))
        if "cpu_time_ratio" in t:
            figs[f"{scene}/{float(step):g}vox/surface_over_today_cpu"] = figure(t["cpu_time_ratio"], "x")
            tg.append(target(figs, f"{scene}/{float(step):g}vox/surface_over_today_cpu", "<=", 1.3))
    return figs, tg


def _benchmark():
    from lfnet.bench.registry import Benchmark

    full = {"shape": 128, "size": 256, "repeats": 5, "quick": False, "no_warp": False, "baseline": None,
            "crop": None, "command": None}  # fmt: skip
    return Benchmark(
        name="shading",
        purpose="lit pictures at coarse steps: shading on the surface against the slab's ends, quality and time",
        sweeps="sphere, torus (analytic normals), head (head_skin, head_bone), MNI152 T1; ½, 1, 2 voxels; jitter",
        measure=measure,
        full=full,
        smoke={**full, "shape": 24, "size": 24, "repeats": 1, "quick": True},
        tables=lambda record: {"table": markdown(record)},
        script="scripts/bench_shading.py",
    )


def __getattr__(name):  # BENCHMARK built on first use: the baseline worker (an older tree) never builds it
    if name == "BENCHMARK":
        return _benchmark()
    raise AttributeError(name)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", help="JSON file to write")
    ap.add_argument("--baseline", help="a tree of the code before issue #22 (lfnet/, data_gen/) for `today`")
    ap.add_argument("--shape", type=int, default=128, help="phantom and analytic volume edge in voxels")
    ap.add_argument("--size", type=int, default=256, help="view width and height in pixels")
    ap.add_argument("--repeats", type=int, default=5, help="timed rounds (median)")
    ap.add_argument("--quick", action="store_true", help="a fast check: 128², sphere and head_skin, 2 repeats")
    ap.add_argument("--no-warp", action="store_true", help="skip the after-warping (jitter) comparison")
    ap.add_argument("--crop", help="PNG of the forehead at 2 voxels: today / after / reference")
    ap.add_argument("--table", metavar="JSON", help="print the markdown table of a result file and exit")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        _baseline_worker(args.shape, args.size, args.repeats)
        return 0
    if args.table:
        print(markdown(json.loads(Path(args.table).read_text())))
        return 0
    if not args.out:
        ap.error("--out is required (or --table)")
    from lfnet.bench.run import run_to_file

    params = {k: getattr(args, k) for k in ("baseline", "shape", "size", "repeats", "quick", "no_warp", "crop")}
    params["command"] = "python scripts/bench_shading.py " + " ".join(argv if argv is not None else sys.argv[1:])
    run_to_file(_benchmark(), params, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
