"""What an ``lfnet-eval`` run writes besides the scores: provenance (machine, device, commit), CSV tables, and the
low / middling / high examples the report draws (``docs/evaluation.md``)."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from lfnet.evaluation import Method

__all__ = ["git_commit", "metrics_rows", "run_info", "save_examples", "write_csv"]


def git_commit(path: str | Path | None = None) -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the checkout holding ``path`` (default: lfnet's)."""
    import lfnet

    where = Path(path) if path is not None else Path(lfnet.__file__).resolve().parent
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        st = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
        return {"commit": sha, "dirty": bool(st.strip())}
    except (OSError, subprocess.SubprocessError) as exc:
        return {"commit": None, "dirty": None, "reason": f"not a git checkout ({type(exc).__name__})"}


def run_info(device: torch.device) -> dict:
    """Where and when a run happened: machine, device, threads, library versions, the commit."""
    import datetime
    import platform

    from lfnet.bench import environment

    return {
        "created": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "host": platform.node(),
        "platform": platform.platform(),
        **environment(device),
        **git_commit(),
    }


def write_csv(path: Path, rows: Sequence[Mapping], columns: Sequence[str]) -> None:
    import csv

    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def metrics_rows(metrics: Mapping) -> list[dict]:
    """``metrics.json`` as CSV rows: split, method, metric, mean, std, n."""
    rows = []
    for split, per_method in metrics.items():
        for method, entry in per_method.items():
            for metric in ("psnr", "ssim", "lpips"):
                s = entry.get(metric)
                if s is not None:
                    rows.append({"split": split, "method": method, "metric": metric, **s})
    return rows


def save_examples(
    path: Path,
    ds,
    methods: Sequence[Method],
    models: Mapping,
    rows: Sequence[Mapping],
    rank_by: str,
    views: Sequence[int],
    device: torch.device,
) -> dict:
    """Low / middling / high light fields of one split (by ``rank_by``'s PSNR) into an ``.npz`` for the report
    (with fewer than three light fields: each once, as ``low``/``high`` or ``only``).

    Arrays: ``target`` uint8 ``[K, n_views, 3, H, W]``, ``pred_{j}`` (method ``j``) the same, ``residual_{j}``
    float16 and ``warped_{j}`` uint8 (network methods: output − warp, and the warp); metadata as JSON in ``meta``.
    """
    from lfnet.evaluation import predict

    mine = sorted((r for r in rows if r["method"] == rank_by), key=lambda r: r["psnr"])
    if not mine:
        return {}
    ranks = {"low": 0, "middling": len(mine) // 2, "high": len(mine) - 1}
    if len(mine) < 3:  # no light field shown twice
        ranks = {"low": 0, "high": len(mine) - 1} if len(mine) == 2 else {"only": 0}
    picks = {label: mine[k] for label, k in ranks.items()}
    arrays: dict[str, list] = {"target": []}
    scores = {}
    for label, r in picks.items():
        item = ds[r["index"]]
        V = item["lightfield"].shape[0]
        vs = [int(v) % V for v in views]
        preds = predict(item, methods, models, device)
        arrays["target"].append(item["lightfield"][vs].numpy())
        for j, m in enumerate(methods):
            p = preds[m.name]
            arrays.setdefault(f"pred_{j}", []).append(_u8(p["out"][vs]))
            if m.has_network:
                arrays.setdefault(f"warped_{j}", []).append(_u8(p["warped"][vs]))
                arrays.setdefault(f"residual_{j}", []).append((p["out"][vs] - p["warped"][vs]).cpu().half().numpy())
        scores[label] = {x["method"]: {"psnr": x["psnr"], "ssim": x["ssim"]} for x in rows if x["index"] == r["index"]}
    meta = {
        "split": ds.split,
        "rank_by": rank_by,
        "views": vs,
        "methods": [m.name for m in methods],
        "labels": list(picks),
        "indices": [r["index"] for r in picks.values()],
        "ids": [[r["volume_id"], r["tf_id"]] for r in picks.values()],
        "scores": scores,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, meta=json.dumps(meta), **{k: np.stack(v) for k, v in arrays.items()})
    return meta


def _u8(x: torch.Tensor) -> np.ndarray:
    return (x.clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
