"""What the re-cast mask misses: its chosen pixels against the oracle's at one budget (issue 20).

The study behind ``scripts/recast_diagnostics.py`` (its thin entry point).

For each scene of ``scripts/bench_recast.py``: the squared error the mask's pixels hold against the oracle's, how
many of the mask's pixels have less error than the oracle's least (wasted budget) or none at all, and how each
ranking spreads its budget over the views by their distance ``|Δ|`` from the reference, with the views' mean
squared error by distance.

With ``--view-powers``, also the share of the oracle's gain that the gather score reaches when each view's scores
are divided by ``|Δ|^γ`` (γ > 0 moves budget to the views next to the reference), at 2, 5 and 10 %; re-cast
pixels are taken from the full render (equal to a re-cast to 1e-6).

    cd scripts && python recast_diagnostics.py [--scenes heart head_4x_baseline] [--budget 0.05]
        [--view-powers 0 0.5 1] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import torch

from lfnet.bench.entries.recast import SCENES, _scene
from lfnet.jsonio import write_json
from lfnet.lightfield import view_offsets
from lfnet.metrics import lightfield_scores
from lfnet.render import render
from lfnet.synthesis.disparity import zbuffer_to_disparity
from lfnet.synthesis.pipeline import synthesise
from lfnet.synthesis.recast import oracle_pixels, select_pixels, write_pixels
from lfnet.synthesis.reliability import reliability_score
from lfnet.synthesis.result import FRONT_HEURISTIC

__all__ = ["RINGS", "diagnose", "main", "view_power_shares"]

RINGS = ((0.0, 1.5), (1.5, 3.0), (3.0, 4.5), (4.5, 99.0))


def diagnose(name: str, budget: float, size: int = 256) -> dict:
    _, volume, tf, cam, settings, rel = _scene(SCENES[name], size)
    truth = render(volume, tf, cam, views="all", heuristics=(), settings=settings).rgb
    warp = synthesise(volume, tf, cam, settings=settings, recast=0, reliability=rel).lightfield
    mask = synthesise(volume, tf, cam, settings=settings, recast=budget, reliability=rel).recast_pixels.numpy()
    oracle = oracle_pixels(warp, truth, budget, cam.reference_view).numpy()
    err = (warp - truth).pow(2).sum(dim=1).reshape(-1).numpy()
    hw = cam.height * cam.width
    mag = view_offsets(cam.grid, dtype=torch.float64).norm(dim=1).numpy()
    per_view = err.reshape(cam.n_views, -1).mean(axis=1)
    least = float(err[oracle].min()) if oracle.size else 0.0
    rings = {}
    for lo, hi in RINGS:
        ring = (mag > lo) & (mag <= hi)
        rings[f"{lo}-{hi}"] = {
            "views": int(ring.sum()),
            "mean_sq_error": float(per_view[ring].mean()) if ring.any() else None,
            "mask_budget_share": float(ring[mask // hw].mean()) if mask.size else 0.0,
            "oracle_budget_share": float(ring[oracle // hw].mean()) if oracle.size else 0.0,
        }
    return {
        "budget": budget,
        "error_held_mask_over_oracle": float(err[mask].sum() / max(err[oracle].sum(), 1e-30)),
        "mask_below_oracle_least": float((err[mask] < least).mean()) if mask.size else 0.0,
        "mask_exact_1e-4": float((err[mask] < 1e-4).mean()) if mask.size else 0.0,
        "rings": rings,
    }


def view_power_shares(name: str, powers, size: int = 256, budgets=(0.02, 0.05, 0.1)) -> dict:
    """Share (%) of the oracle's gain in dB by the gather score divided by ``|Δ|^γ`` per view, per budget and γ."""
    _, volume, tf, cam, settings, rel = _scene(SCENES[name], size)
    truth = render(volume, tf, cam, views="all", heuristics=(), settings=settings).rgb
    exact = truth.permute(0, 2, 3, 1).reshape(-1, 3)
    ref = cam.reference_view
    base = synthesise(volume, tf, cam, settings=settings, recast=0, reliability=rel, track_front=True)
    p0 = lightfield_scores(base.lightfield, truth, ref)["psnr"]["mean"]
    r = base.reference_render
    front = zbuffer_to_disparity(r.depth[FRONT_HEURISTIC][0], cam).to(torch.float32)
    gather = dataclasses.replace(rel, method="gather")
    score = reliability_score(base.disparity, cam.grid, front, r.alpha[0], gather, r.rgb[0])
    mag = view_offsets(cam.grid, dtype=torch.float32).norm(dim=1).clamp(min=1.0).reshape(-1, 1, 1)

    def psnr_after(flat):
        return lightfield_scores(write_pixels(base.lightfield.clone(), flat, exact[flat]), truth, ref)["psnr"]["mean"]

    out = {}
    for b in budgets:
        po = psnr_after(oracle_pixels(base.lightfield, truth, b, ref))
        out[str(b)] = {str(g): 100 * (psnr_after(select_pixels(score / mag**g, b, ref)) - p0) / (po - p0)
                       for g in powers}  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", nargs="*", default=["heart", "head_4x_baseline"])
    ap.add_argument("--budget", type=float, default=0.05)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--view-powers", type=float, nargs="*", default=[])
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    result = {name: diagnose(name, a.budget, a.size) for name in a.scenes}
    if a.view_powers:
        for name in a.scenes:
            result[name]["view_power_shares"] = view_power_shares(name, a.view_powers, a.size)
            print(f"{name}: share of the oracle's gain by |Δ|^-γ, per budget and γ: "
                  f"{result[name]['view_power_shares']}")  # fmt: skip
    for name, r in result.items():
        print(f"{name}: the mask holds {100 * r['error_held_mask_over_oracle']:.0f} % of the oracle's error; "
              f"{100 * r['mask_below_oracle_least']:.0f} % of its pixels below the oracle's least, "
              f"{100 * r['mask_exact_1e-4']:.0f} % exact")  # fmt: skip
        for ring, v in r["rings"].items():
            print(f"  |Δ| in ({ring}]: {v['views']} views, mean sq error {v['mean_sq_error']:.3g}, budget mask "
                  f"{100 * v['mask_budget_share']:.1f} % / oracle {100 * v['oracle_budget_share']:.1f} %")  # fmt: skip
    if a.out:
        write_json(a.out, result, indent=2)
