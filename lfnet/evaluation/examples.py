"""The low / middling / high example light fields of a split that the report draws (``examples/{split}.npz``)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from lfnet.evaluation.methods import Method, predict
from lfnet.images import quantise

__all__ = ["save_examples"]


def save_examples(
    path: Path,
    ds,
    methods: Sequence[Method],
    models: Mapping,
    rows: Sequence[Mapping],
    rank_by: str,
    views: Sequence[int],
    device: torch.device,
    scenes=None,
) -> dict:
    """Low / middling / high light fields of one split (by ``rank_by``'s PSNR) into an ``.npz`` for the report
    (with fewer than three light fields: each once, as ``low``/``high`` or ``only``).

    Arrays: ``target`` uint8 ``[K, n_views, 3, H, W]``, ``pred_{j}`` (method ``j``) the same, ``residual_{j}``
    float16 and ``warped_{j}`` uint8 (network methods: output − warp, and the warp); metadata as JSON in ``meta``.
    """
    mine = sorted((r for r in rows if r["method"] == rank_by), key=lambda r: r["psnr"])
    if not mine:
        return {}
    ranks = {"low": 0, "middling": len(mine) // 2, "high": len(mine) - 1}
    if len(mine) < 3:  # no light field shown twice
        ranks = {"low": 0, "high": len(mine) - 1} if len(mine) == 2 else {"only": 0}
    picks = {label: mine[k] for label, k in ranks.items()}
    cache: dict = {}
    arrays: dict[str, list] = {"target": []}
    scores = {}
    for label, r in picks.items():
        item = ds[r["index"]]
        V = item["lightfield"].shape[0]
        vs = [int(v) % V for v in views]
        needs = scenes is not None and any(m.needs_scene for m in methods)
        preds = predict(item, methods, models, device, scenes(ds.manifest, item, cache) if needs else None)
        arrays["target"].append(item["lightfield"][vs].numpy())
        for j, m in enumerate(methods):
            p = preds[m.name]
            arrays.setdefault(f"pred_{j}", []).append(quantise(p["out"][vs]))
            if m.has_network:
                arrays.setdefault(f"warped_{j}", []).append(quantise(p["warped"][vs]))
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
