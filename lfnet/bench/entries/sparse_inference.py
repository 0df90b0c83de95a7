"""``sparse_inference``: sparse vs dense residual inference on a 256² 8×8 light field (docs/benchmarks.md,
"Sparse residual inference").

Times, in one run, medians over ``--repeats`` calls after a warm-up:

- ``warp_ms``: ``lfnet.synthesis.warp.warp_light_field`` of the reference view to the 64 views (numba, into a
  preallocated buffer, as synthesis does), timed alternately with each network measurement (the ratio
  ``vs_warp`` of each row uses the warp timed next to it: on a shared machine both see the same load);
- ``dense_ms``: the residual network on the whole light field (the paper's 4×8 AngularEDSR, untrained — the
  time does not depend on the weights — with channels-last convolutions as ``load_network`` sets them);
- ``sparse_ms``: :func:`lfnet.learn.sparse.sparse_residual` for flagged shares of 1, 2, 5, 10 and 20 % of the
  pixels, for three layouts of the flagged pixels (the same pixels in every view):

  - ``edges``: a band along the depth edges of the disparity map (where warping fails: silhouettes);
  - ``blobs``: compact blobs (the top share of smoothed noise);
  - ``scattered``: pixels drawn uniformly (the worst case: nearly every tile holds one);

  and with every pixel flagged (``every_tile_flagged``: the dense residual computed tile by tile).

The target of issue 14 is a network time at most twice the warp's at a 5 % flagged share. The scene is synthetic:
a smooth random reference view and a disparity map of a background plane and four discs in front of and behind it
(|d| ≤ 1.5 px per view step).

    .venv/bin/python scripts/bench_sparse_inference.py --out runs/bench_sparse.json
    lfnet-bench run sparse_inference
"""

from __future__ import annotations  # noqa: I001  (lfnet before torch, below)

import argparse
import time
from pathlib import Path

import lfnet  # noqa: F401  (first: sets OMP_WAIT_POLICY=PASSIVE before torch and numba load OpenMP)
import numpy as np
import torch
from scipy import ndimage

from lfnet.bench.record import figure, target
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.bench.timing import Timing, time_paired
from lfnet.evaluation.provenance import run_info
from lfnet.learn.models import AngularEDSR, GeometryAwareEDSR, use_channels_last
from lfnet.learn.sparse import flagged_tiles, receptive_halo, sparse_residual
from lfnet.synthesis.warp import warp_light_field

SHARES = (0.01, 0.02, 0.05, 0.10, 0.20)
LAYOUTS = ("edges", "blobs", "scattered")
TARGET_SHARE, TARGET_RATIO = 0.05, 2.0


def _paired_ms(fn, ref, repeats: int) -> tuple[Timing, Timing]:
    """``fn()`` and ``ref()`` timed alternately after one warm-up of each (:func:`lfnet.bench.timing.time_paired`):
    on a shared machine both see the same load, so their ratio is steadier than either time."""
    return time_paired(fn, ref, repeats)


def scene(size: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """A smooth random reference view ``[1, 3, S, S]`` and a disparity of a plane and four discs ``[1, 1, S, S]``."""
    rng = np.random.default_rng(seed)
    ref = np.stack([ndimage.gaussian_filter(rng.random((size, size)), 3) for _ in range(3)])
    ref = (ref - ref.min()) / (ref.max() - ref.min())
    y, x = np.mgrid[0:size, 0:size] / size
    d = np.full((size, size), 0.2)
    for cy, cx, r, dv in (
        (0.3, 0.3, 0.18, 1.5),
        (0.65, 0.6, 0.22, -1.0),
        (0.3, 0.75, 0.1, 1.0),
        (0.75, 0.25, 0.12, 0.8),
    ):
        d[(y - cy) ** 2 + (x - cx) ** 2 < r**2] = dv
    return torch.from_numpy(ref[None]).float(), torch.from_numpy(d[None, None]).float()


def flag_mask(layout: str, share: float, disparity: torch.Tensor, seed: int = 0) -> torch.Tensor:
    """``[H, W]`` bool with ``round(share·H·W)`` flagged pixels laid out as ``layout`` (module docstring)."""
    h, w = disparity.shape[-2:]
    rng = np.random.default_rng(seed)
    jitter = 1e-6 * rng.random((h, w))  # breaks ties at random
    if layout == "edges":
        d = disparity[0, 0].numpy()
        edge = (np.abs(np.diff(d, axis=0, prepend=d[:1])) + np.abs(np.diff(d, axis=1, prepend=d[:, :1]))) > 0
        score = -ndimage.distance_transform_edt(~edge) + jitter
    elif layout == "blobs":
        score = ndimage.gaussian_filter(rng.standard_normal((h, w)), 12) + jitter
    elif layout == "scattered":
        score = rng.random((h, w))
    else:
        raise ValueError(f"unknown layout {layout!r}; known: {', '.join(LAYOUTS)}")
    k = round(share * h * w)
    flat = torch.zeros(h * w, dtype=torch.bool)
    flat[torch.from_numpy(np.argsort(-score, axis=None)[:k].copy())] = True
    return flat.view(h, w)


def measure(params: dict, log=print) -> Measured:
    t_start = time.perf_counter()
    size, repeats, tiles_, shares, layouts = (params[k] for k in ("size", "repeats", "tiles", "shares", "layouts"))
    grid = (8, 8)
    ref, disparity = scene(size)
    buf = torch.empty(1, 64, 3, size, size)
    warp = lambda: warp_light_field(ref, disparity, grid, out=buf)  # noqa: E731
    warped = warp_light_field(ref, disparity, grid)
    cls = AngularEDSR if params["net"] == "angular_edsr" else GeometryAwareEDSR
    net = use_channels_last(cls(grid=grid, n_resblocks=4, n_feats=8, act="elu").eval().requires_grad_(False))
    halo = receptive_halo(net)
    figs = {}
    with torch.no_grad():
        dense = net(warped, disparity)
        dense_t, warp_t = _paired_ms(lambda: net(warped, disparity), warp, repeats)
        dense_ms, warp_ms = dense_t.median, warp_t.median
        figs["dense_ms"], figs["warp_ms"] = figure(dense_t, "ms"), figure(warp_t, "ms")
        log(f"dense {dense_ms:.0f} ms, warp {warp_ms:.1f} ms ({dense_ms / warp_ms:.0f}×), halo {halo} px")
        rows, max_err, every = [], 0.0, {}
        full = torch.ones(size, size, dtype=torch.bool)
        for tile in tiles_:
            fn = lambda t=tile: sparse_residual(net, warped, disparity, full, tile=t)  # noqa: E731
            s_t, w_t = _paired_ms(fn, warp, repeats)
            every[tile] = {"sparse_ms": s_t.median, "warp_ms": w_t.median, "vs_dense": s_t.median / dense_ms}
            figs[f"tile{tile}/every_tile_ms"] = figure(s_t, "ms")
            log(f"tile {tile} every tile flagged: {every[tile]['sparse_ms']:.0f} ms "
                f"({every[tile]['vs_dense']:.3f} of dense)")  # fmt: skip
            for layout in layouts:
                for share in shares:
                    mask = flag_mask(layout, share, disparity)
                    tiles = flagged_tiles(mask[None, None], tile)
                    res = sparse_residual(net, warped, disparity, mask, tile=tile)
                    max_err = max(max_err, float((res - dense)[..., mask].abs().max()))
                    fn = lambda m=mask, t=tile: sparse_residual(net, warped, disparity, m, tile=t)  # noqa: E731
                    s_t, w_t = _paired_ms(fn, warp, repeats)
                    ms, w_ms = s_t.median, w_t.median
                    rows.append({
                        "tile": tile, "layout": layout, "share": share, "pixel_share": float(mask.float().mean()),
                        "tile_share": float(tiles.float().mean()), "tiles": int(tiles.sum()), "sparse_ms": ms,
                        "warp_ms": w_ms, "vs_dense": ms / dense_ms, "vs_warp": ms / w_ms,
                    })  # fmt: skip
                    key = f"tile{tile}/{layout}/{100 * share:g}%"
                    figs[f"{key}/sparse_ms"] = figure(s_t, "ms")
                    figs[f"{key}/vs_warp"] = figure(ms / w_ms, "x")
                    log(f"tile {tile} {layout:9s} {100 * share:4.0f} %: {int(tiles.sum()):3d} tiles, {ms:7.1f} ms "
                        f"({ms / dense_ms:.3f} of dense, {ms / w_ms:.1f}× the warp)")  # fmt: skip
    met = {
        f"tile {r['tile']}, {r['layout']}": r["vs_warp"] <= TARGET_RATIO
        for r in rows
        if abs(r["share"] - TARGET_SHARE) < 1e-9
    }
    figs["max_abs_diff_on_flagged"] = figure(max_err, "")
    targets = [target(figs, k, "<=", TARGET_RATIO) for k in figs
               if k.endswith(f"/{100 * TARGET_SHARE:g}%/vs_warp")]  # fmt: skip
    targets.append(target(figs, "max_abs_diff_on_flagged", "<=", 1e-4))
    result = {
        "command": "scripts/bench_sparse_inference.py",
        "environment": run_info(torch.device("cpu")),
        "config": {
            "size": size,
            "grid": list(grid),
            "net": f"{cls.__name__}(n_resblocks=4, n_feats=8, elu), untrained, channels-last",
            "tiles": tiles_,
            "repeats": repeats,
        },
        "halo": halo,
        "warp_ms": warp_ms,
        "dense_ms": dense_ms,
        "max_abs_diff_on_flagged": max_err,
        "rows": rows,
        "every_tile_flagged": every,
        "target": {
            "rule": f"sparse_ms <= {TARGET_RATIO:g} x warp_ms at a {100 * TARGET_SHARE:g} % flagged share",
            "met": met,
        },
        "wall_s": time.perf_counter() - t_start,
    }
    log(f"warp {warp_ms:.1f} ms, dense {dense_ms:.0f} ms, halo {halo} px, max |sparse - dense| on flagged "
        f"{max_err:.1e}; target met: {met}")  # fmt: skip
    return Measured(result, figs, targets)


def table(record: dict) -> str:
    """Per tile size, layout and flagged share: tiles, sparse ms, its share of dense and its ratio to the warp."""
    lines = [f"Dense network {record['dense_ms']:.0f} ms, warp {record['warp_ms']:.1f} ms, halo {record['halo']} px, "
             f"max |sparse − dense| on flagged pixels {record['max_abs_diff_on_flagged']:.1e}.", "",
             "| tile | layout | flagged | tiles | sparse ms | of dense | × the warp |",
             "|---:|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in record["rows"]:
        lines.append(f"| {r['tile']} | {r['layout']} | {100 * r['share']:g} % | {r['tiles']} | {r['sparse_ms']:.1f} | "
                     f"{r['vs_dense']:.3f} | {r['vs_warp']:.1f} |")  # fmt: skip
    for tile, e in record["every_tile_flagged"].items():
        lines.append(f"| {tile} | every tile | 100 % | all | {e['sparse_ms']:.1f} | {e['vs_dense']:.3f} | "
                     f"{e['sparse_ms'] / e['warp_ms']:.1f} |")  # fmt: skip
    return "\n".join(lines)


FULL = {"size": 256, "tiles": [32, 16], "shares": list(SHARES), "layouts": list(LAYOUTS), "net": "angular_edsr",
        "repeats": 3}  # fmt: skip

BENCHMARK = Benchmark(
    name="sparse_inference",
    purpose="sparse (flagged tiles only) against dense residual-network inference, and against the warp's time",
    sweeps="256² 8×8 synthetic scene; tiles 32/16; flagged shares 1–20 %; edge, blob and scattered layouts",
    measure=measure,
    full=FULL,
    smoke={"size": 32, "tiles": [16], "shares": [0.05], "layouts": ["edges"], "net": "angular_edsr", "repeats": 1},
    tables=lambda record: {"rows": table(record)},
    script="scripts/bench_sparse_inference.py",
)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=FULL["size"])
    p.add_argument("--tiles", type=int, nargs="+", default=FULL["tiles"])
    p.add_argument("--shares", type=float, nargs="+", default=FULL["shares"])
    p.add_argument("--layouts", nargs="+", default=FULL["layouts"])
    p.add_argument("--net", choices=["angular_edsr", "ours"], default=FULL["net"])
    p.add_argument("--repeats", type=int, default=FULL["repeats"])
    p.add_argument("--out", type=Path, default=Path("bench_sparse.json"))
    args = vars(p.parse_args(argv))
    run_to_file(BENCHMARK, {k: v for k, v in args.items() if k != "out"}, args["out"])
