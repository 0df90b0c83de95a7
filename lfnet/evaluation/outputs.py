"""The CSV tables an ``lfnet-eval`` run (and the sweep) writes."""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

__all__ = ["metrics_rows", "write_csv"]


def write_csv(path: Path, rows: Sequence[Mapping], columns: Sequence[str]) -> None:
    """Write ``rows`` under ``columns``; an undefined value (``None``) is an empty cell.

    Raises:
        ValueError: for a NaN or infinite number in a written column (DESIGN §6: write ``None`` and a reason), before
            anything is written.
    """
    for i, r in enumerate(rows):
        for c in columns:
            v = r.get(c)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{path.name}: row {i}, column {c!r} is {v}; write None (an empty cell) and a reason")
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def metrics_rows(metrics: Mapping) -> list[dict]:
    """``metrics.json`` as CSV rows: split, method, metric, mean, std, n (``lpips``/``st_lpips`` where scored), and
    undefined mean is an empty cell, its reason is in ``metrics.json``)."""
    rows = []
    for split, per_method in metrics.items():
        for method, entry in per_method.items():
            for metric in ("psnr", "ssim", "lpips", "st_lpips"):
                s = entry.get(metric)
                if s is not None:
                    rows.append({"split": split, "method": method, "metric": metric, **s})
    return rows
