"""What the page's warp gives up against the server's (issue #29), in PSNR against the exact light field.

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
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lfnet.images import quantise  # noqa: E402
from lfnet.jsonio import write_json  # noqa: E402
from lfnet.metrics import lightfield_scores  # noqa: E402
from lfnet.serve.scene import Pose  # noqa: E402
from tests.page_warp import python_views  # noqa: E402


def scene_of(overrides: list[str]):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from lfnet.serve.run import build_scene

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        cfg = compose(config_name="serve", overrides=overrides)
    return build_scene(OmegaConf.to_container(cfg, resolve=True))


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
    return python_views(ref, inputs)


def score(lf: torch.Tensor, exact: torch.Tensor, ref_view: int) -> float:
    return float(lightfield_scores(lf.clamp(0, 1), exact, ref_view)["psnr"]["mean"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench_client_warp.json"))
    ap.add_argument("--poses", type=float, nargs="+", default=[0.0, 40.0], help="azimuths (degrees)")
    args = ap.parse_args()
    scene = scene_of([])
    rows = []
    for az in args.poses:
        base = replace(scene.initial_state(), pose=Pose(az, 10.0 if az else 0.0, scene.pose0.distance))
        cam = scene.camera(base.pose)
        exact = torch.empty(cam.n_views, 3, cam.height, cam.width)
        views = list(range(cam.n_views))
        exact[:] = scene.exact(base, views)[0].cpu()
        for name, change in (("1 reference", {}), ("2 references", {"references": 2}),
                             ("4 references", {"references": 4}), ("2 layers", {"layers": 2}),
                             ("4 layers", {"layers": 4})):  # fmt: skip
            state = replace(base, settings=replace(base.settings, **change))
            server = scene.warp(state).lightfield.cpu()
            page = page_lightfield(scene, state)
            row = {"azimuth": az, "case": name, "server_psnr": score(server, exact, cam.reference_view),
                   "page_psnr": score(page, exact, cam.reference_view)}  # fmt: skip
            row["page_minus_server_db"] = row["page_psnr"] - row["server_psnr"]
            print(json.dumps(row), flush=True)
            rows.append(row)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, {"scene": "lfnet-serve default head, 256², 8×8", "rows": rows}, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
