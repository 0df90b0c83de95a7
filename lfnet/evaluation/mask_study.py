"""The learned reliability mask against the analytic mask and the oracle (issue 14; docs/results/mask.md).

The study behind ``scripts/mask_study.py`` (its thin entry point).

For every light field of the unseen splits of each family's data set, the two_layer warp is re-cast at each budget
(1 %, 2 %, 5 % of the non-reference pixels) where each mask ranks the pixels highest:

- ``analytic``: :func:`lfnet.synthesis.reliability.reliability_score` as ``lfnet-eval`` computes it on a data set
  (without the transparency term: the data sets store no accumulated opacity);
- ``learned``: the trained :class:`lfnet.learn.mask.MaskNet` (its ``last.ckpt``: the best-per-split checkpoints
  were chosen on these very splits);
- ``oracle``: the pixels with the largest true squared error (:func:`lfnet.synthesis.recast.oracle_pixels`).

A re-cast pixel takes the stored ray-cast colour: the data set's light field is the same render as
``render_rays``, quantised to 8 bits (``tests/test_evaluation.py``), so this is the exact re-cast to ½ / 255 without
re-rendering the scenes. PSNR per light field is the project's (mean over the non-reference views); the table gives
the mean ± standard deviation over light fields, and the share of the analytic → oracle gap that the learned
mask closes, ``(learned − analytic) / (oracle − analytic)`` of the means. Also the time of each mask's score per
light field (median of the light fields, one thread).

    python scripts/mask_study.py --data data/small --runs runs/mask --out runs/mask_study [--families head heart]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from lfnet.dataset.reader import open_dataset
from lfnet.jsonio import write_json
from lfnet.learn.mask import load_mask, psnr_after_recast
from lfnet.learn.mask_module import mask_item
from lfnet.synthesis.recast import oracle_pixels, select_pixels
from lfnet.synthesis.reliability import reliability_score

__all__ = ["BUDGETS", "MASKS", "SPLITS", "main", "markdown", "study_split"]

BUDGETS = (0.01, 0.02, 0.05)
SPLITS = ("unseen_volume", "unseen_tf")
MASKS = ("analytic", "learned", "oracle")


def _ms(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return 1e3 * (time.perf_counter() - t0), out


def study_split(ds, net, max_samples: int | None) -> dict:
    n = len(ds) if max_samples is None else min(len(ds), max_samples)
    psnr = {"warp": []} | {f"{m}@{b}": [] for m in MASKS for b in BUDGETS}
    times = {"analytic": [], "learned": []}
    for i in range(n):
        it = mask_item(ds, i, disp_scale=net.disp_scale)
        warped, target, rv = it["warped"], it["target"], it["reference_view"]
        ref, disp, front = target[rv], it["disparity"], it["front"]
        t_a, analytic = _ms(lambda: reliability_score(disp, net.grid, colour=ref))  # noqa: B023
        t_l, learned = _ms(lambda: net.score(warped, ref, disp, front))  # noqa: B023
        times["analytic"].append(t_a)
        times["learned"].append(t_l)
        psnr["warp"].append(psnr_after_recast(warped, target, torch.empty(0, dtype=torch.int64), rv))
        for b in BUDGETS:
            picks = {
                "analytic": select_pixels(analytic, b, rv),
                "learned": select_pixels(learned, b, rv),
                "oracle": oracle_pixels(warped, target, b, rv),
            }
            for m, flat in picks.items():
                psnr[f"{m}@{b}"].append(psnr_after_recast(warped, target, flat, rv))
    out = {"n": n, "psnr": {}, "gap_closed": {}, "score_ms": {k: statistics.median(v) for k, v in times.items()}}
    for k, v in psnr.items():
        out["psnr"][k] = {"mean": statistics.fmean(v), "std": statistics.pstdev(v), "per_lightfield": v}
    for b in BUDGETS:
        a, learned_, o = (out["psnr"][f"{m}@{b}"]["mean"] for m in MASKS)
        out["gap_closed"][str(b)] = (learned_ - a) / (o - a) if o - a > 1e-9 else None
        # per light field: does the learned mask beat the analytic one?
        la = zip(out["psnr"][f"learned@{b}"]["per_lightfield"], out["psnr"][f"analytic@{b}"]["per_lightfield"])
        out.setdefault("learned_wins", {})[str(b)] = sum(x > y for x, y in la) / n
    return out


def markdown(results: dict) -> str:
    lines = [
        "| family | split | budget | warp | analytic | learned | oracle | gap closed | learned > analytic |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for fam, splits in results["families"].items():
        for split, r in splits.items():
            p = r["psnr"]
            for b in BUDGETS:
                cell = {k: f"{v['mean']:.2f} ± {v['std']:.2f}" for k, v in p.items()}.__getitem__
                g = r["gap_closed"][str(b)]
                lines.append(
                    f"| {fam} | {split} | {100 * b:g} % | {cell('warp')} | {cell(f'analytic@{b}')} | "
                    f"{cell(f'learned@{b}')} | {cell(f'oracle@{b}')} | {'—' if g is None else f'{100 * g:.0f} %'} | "
                    f"{100 * r['learned_wins'][str(b)]:.0f} % of {r['n']} |"
                )
    lines += ["", "| family | split | analytic score (ms) | learned score (ms) |", "|---|---|---|---|"]
    for fam, splits in results["families"].items():
        for split, r in splits.items():
            lines.append(f"| {fam} | {split} | {r['score_ms']['analytic']:.1f} | {r['score_ms']['learned']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/small", help="folder holding one data set per family")
    ap.add_argument("--runs", default="runs/mask", help="folder holding {family}/checkpoints/last.ckpt")
    ap.add_argument("--out", default="runs/mask_study")
    ap.add_argument("--families", nargs="+", default=["head", "heart"])
    ap.add_argument("--max-samples", type=int, default=None, help="light fields per split (default: all)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict = {"budgets": list(BUDGETS), "families": {}, "checkpoints": {}}
    for fam in args.families:
        ckpt = Path(args.runs) / fam / "checkpoints" / "last.ckpt"
        net = load_mask(ckpt)
        results["checkpoints"][fam] = str(ckpt)
        splits = open_dataset(Path(args.data) / fam)
        results["families"][fam] = {}
        for split in SPLITS:
            t0 = time.perf_counter()
            r = study_split(splits[split], net, args.max_samples)
            results["families"][fam][split] = r
            g = ", ".join(f"{100 * float(b):g} %: {v:.2f}" for b, v in r["gap_closed"].items() if v is not None)
            print(f"{fam}/{split}: {r['n']} light fields in {time.perf_counter() - t0:.0f} s; gap closed {g}")
        write_json(out / "mask_study.json", results, indent=2)
    (out / "mask_study.md").write_text(markdown(results))
    print(markdown(results))
    print(f"wrote {out / 'mask_study.json'} and {out / 'mask_study.md'}")
