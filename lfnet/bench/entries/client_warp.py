"""``client_warp``: what the page's warp gives up against the server's (issue #29), in PSNR against the exact light
field.

The page warps each view from its nearest reference (the server blends the candidates by their reliability) and
composites layers by the layered warp's backward method (the server's default is the splat). Both are computed
here in Python on the reference frames the server sends (lossless colour, as ``format=png``): the page's views
equal these to ~90 dB (``tests/test_client_warp.py``, ``bench_serve.json``'s ``agreement_db``), so this is the
page's quality without a browser. The default head of ``lfnet-serve`` (256², 8×8, lit), at the initial pose and
at a turned one.

    python scripts/bench_client_warp.py --out runs/bench_client_warp.json
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from lfnet.bench.record import figure
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.bench.scenes import checkout_helper, no_checkout
from lfnet.images import quantise
from lfnet.metrics import lightfield_scores
from lfnet.render import render


def scene_of(overrides: list[str]):
    from omegaconf import OmegaConf

    from lfnet.config.hydra import compose
    from lfnet.serve.run import build_scene

    return build_scene(OmegaConf.to_container(compose("serve", overrides), resolve=True))


def page_lightfield(scene, state) -> torch.Tensor:
    """The page's views of ``state``'s full-quality reference frame (``tests/page_warp.python_views``)."""
    cast = scene.reference(state, "full")
    cam = cast.camera
    ref = {"width": cam.width, "height": cam.height, "grid": list(cam.grid), "layers": cast.layers,
           "nearest": cast.nearest, "refineSteps": scene.refine_steps,
           "background": list(scene.render_settings.background)}  # fmt: skip
    inputs = []
    for i, v in enumerate(cast.views):
        rgba = quantise(cast.rgba[i]).transpose(0, 2, 3, 1)  # [K, H, W, 4] as a PNG payload decodes
        if cast.layers == 1:
            rgba[..., 3] = 255
        disp = cast.disparity[i].numpy().astype("<f2").astype(np.float32)  # the half floats sent
        inputs.append({"pos": (v // cam.cols, v % cam.cols), "rgba": rgba, "disparity": disp})
    return checkout_helper("page_warp").python_views(ref, inputs)


def score(lf: torch.Tensor, exact: torch.Tensor, ref_view: int) -> float:
    return float(lightfield_scores(lf.clamp(0, 1), exact, ref_view)["psnr"]["mean"])


CASES = {"1 reference": {}, "2 references": {"references": 2}, "4 references": {"references": 4},
         "2 layers": {"layers": 2}, "4 layers": {"layers": 4}}  # fmt: skip


def measure(params: dict, log=print) -> Measured:
    from lfnet.serve.scene import Pose

    scene = scene_of(params["overrides"])
    rows, figs, targets = [], {}, []
    for az in params["poses"]:
        base = replace(scene.initial_state(), pose=Pose(az, 10.0 if az else 0.0, scene.pose0.distance))
        cam = scene.camera(base.pose)
        exact = render(scene.volume, base.tf, cam, views="all", settings=scene.render_settings).rgb.cpu()
        for name in params["cases"]:
            state = replace(base, settings=replace(base.settings, **CASES[name]))
            server = scene.warp(state).lightfield.cpu()
            page = page_lightfield(scene, state)
            row = {"azimuth": az, "case": name, "server_psnr": score(server, exact, cam.reference_view),
                   "page_psnr": score(page, exact, cam.reference_view)}  # fmt: skip
            row["page_minus_server_db"] = row["page_psnr"] - row["server_psnr"]
            log(json.dumps(row))
            rows.append(row)
            key = f"az{az:g}/{name.replace(' ', '_')}"
            for k in ("server_psnr", "page_psnr", "page_minus_server_db"):
                figs[f"{key}/{k}"] = figure(row[k], "dB")
    label = "lfnet-serve default head, 256², 8×8" if not params["overrides"] else " ".join(params["overrides"])
    return Measured({"scene": label, "rows": rows}, figs, targets)


def table(record: dict) -> str:
    """Server and page PSNR per case and pose (the table of docs/benchmarks.md, "The warp in the browser")."""
    poses = list(dict.fromkeys(r["azimuth"] for r in record["rows"]))
    lines = ["| case | " + " | ".join(f"azimuth {a:g}°: server / page (dB)" for a in poses) + " |",
             "|---|" + "---:|" * len(poses)]  # fmt: skip
    for case in dict.fromkeys(r["case"] for r in record["rows"]):
        cells = {r["azimuth"]: f"{r['server_psnr']:.2f} / {r['page_psnr']:.2f}" for r in record["rows"]
                 if r["case"] == case}  # fmt: skip
        lines.append(f"| {case} | " + " | ".join(cells.get(a, "–") for a in poses) + " |")
    return "\n".join(lines)


FULL = {"overrides": [], "poses": [0.0, 40.0], "cases": list(CASES)}
SMOKE = ["camera.width=24", "camera.height=24", "volume.shape=[24,24,24]", "camera.rows=3", "camera.cols=3"]

BENCHMARK = Benchmark(
    name="client_warp",
    purpose="what the page's warp (nearest reference, backward layers) gives up against the server's, in PSNR",
    sweeps="lfnet-serve's default head (256², 8×8, lit) at two poses; 1/2/4 references, 2/4 layers",
    measure=measure,
    full=FULL,
    smoke={"overrides": SMOKE, "poses": [40.0], "cases": ["1 reference", "2 layers"]},
    tables=lambda record: {"cases": table(record)},
    script="scripts/bench_client_warp.py",
    available=no_checkout,
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_client_warp.json"))
    ap.add_argument("--poses", type=float, nargs="+", default=[0.0, 40.0], help="azimuths (degrees)")
    args = ap.parse_args(argv)
    run_to_file(BENCHMARK, {"poses": args.poses}, args.out)


if __name__ == "__main__":
    main()
