"""Why a trained residual network does or does not beat the warp: the statistics of ``lfnet.evaluation.residuals``.

For every checkpoint and split: the residual the network adds vs the one a perfect network would add — its
amplitude, its direction (correlation), the share of the warp's squared error it removes, and what the same
residual would remove at its best scale. Writes a JSON file and prints a markdown table (docs/results/). The command
behind ``scripts/residual_diagnostics.py`` (its thin entry point); it lives in :mod:`lfnet.report` because it prints
the report's table (:func:`lfnet.report.tables.residual_blocks`).

python scripts/residual_diagnostics.py DATA_ROOT CKPT [CKPT ...] [--max-samples N] [--out FILE.json]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from tqdm import tqdm

from lfnet.dataset.reader import open_dataset
from lfnet.evaluation.methods import build_model, parse_methods, predict
from lfnet.evaluation.residuals import residual_statistics, summarise_residuals
from lfnet.evaluation.scoring import pick_indices
from lfnet.jsonio import write_json
from lfnet.report.build import render_markdown
from lfnet.report.tables import residual_blocks

__all__ = ["main", "residual_diagnostics"]


def residual_diagnostics(data_root: str, checkpoints: list[str], splits: list[str], max_samples: int | None) -> dict:
    """The residual statistics of every checkpoint on the ``splits`` of the data set at ``data_root`` (at most
    ``max_samples`` evenly spaced light fields per split): ``{"data_root", "checkpoints", "splits": {split: {method:
    summary}}}``, the ``residuals.json`` that :func:`lfnet.report.tables.residual_blocks` reads."""
    data = open_dataset(data_root)
    methods = parse_methods([f"ckpt:{c}" for c in checkpoints])
    grid = next(iter(data.values())).grid
    models = {m.name: build_model(m, grid) for m in methods}
    result: dict = {"data_root": data_root, "checkpoints": checkpoints, "splits": {}}
    with torch.no_grad():
        for split in splits:
            ds = data[split]
            rows: dict[str, list] = {m.name: [] for m in methods}
            for i in tqdm(pick_indices(len(ds), max_samples), desc=split, unit="LF"):
                item = ds[i]
                target = item["lightfield"].float() / 255.0
                ref_view = item["camera"].reference_view
                for name, p in predict(item, methods, models, torch.device("cpu")).items():
                    rows[name].append(residual_statistics(p["out"], p["warped"], target, ref_view))
            result["splits"][split] = {name: summarise_residuals(r) for name, r in rows.items()}
    return result


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_root")
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--splits", nargs="*", default=["unseen_volume", "unseen_tf"])
    ap.add_argument("--max-samples", type=int, default=None, help="evenly spaced light fields per split")
    ap.add_argument("--out", default=None, help="JSON output (default: print only)")
    args = ap.parse_args(argv)
    result = residual_diagnostics(args.data_root, args.checkpoints, args.splits, args.max_samples)
    print(render_markdown(residual_blocks(result)))
    if args.out:
        write_json(Path(args.out), result, indent=1)
