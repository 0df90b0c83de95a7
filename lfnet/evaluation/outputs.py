"""The CSV tables an ``lfnet-eval`` run (and the sweep) writes."""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

__all__ = ["metrics_rows", "write_csv"]


def write_csv(path: Path, rows: Sequence[Mapping], columns: Sequence[str]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def metrics_rows(metrics: Mapping) -> list[dict]:
    """``metrics.json`` as CSV rows: split, method, metric, mean, std, n (``lpips``/``st_lpips`` where scored)."""
    rows = []
    for split, per_method in metrics.items():
        for method, entry in per_method.items():
            for metric in ("psnr", "ssim", "lpips", "st_lpips"):
                s = entry.get(metric)
                if s is not None:
                    rows.append({"split": split, "method": method, "metric": metric, **s})
    return rows
