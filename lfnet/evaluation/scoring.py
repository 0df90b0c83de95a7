"""Scoring synthesis methods on the splits of a data set (``lfnet-eval``; ``docs/evaluation.md``).

Every method (:mod:`lfnet.evaluation.methods`) is scored against the stored, ray-cast light field with
:mod:`lfnet.metrics` — means and standard deviations over light fields of the per-light-field mean over views,
**excluding the reference view** (DESIGN §4); per-view arrays are means over light fields in grid order. The
timing of the paper's Table 1 for each method is in :mod:`lfnet.evaluation.timing`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from lfnet.evaluation.methods import Method, build_model, mask_model, parse_methods, predict
from lfnet.jsonio import write_json
from lfnet.metrics import STLPIPS_MIN_SIZE, LpipsMetric, StLpipsMetric, lightfield_scores, score_text, summarise

__all__ = ["PERCEPTUAL", "evaluate", "evaluate_split", "pick_indices"]


def pick_indices(n: int, max_samples: int | None) -> list[int]:
    """``max_samples`` evenly spaced indices of ``0 … n−1`` (all when ``None`` or ≥ n).

    >>> pick_indices(10, 3)
    [0, 4, 9]
    """
    if max_samples is None or max_samples >= n:
        return list(range(n))
    if max_samples < 1:
        raise ValueError(f"max_samples must be >= 1 or null; got {max_samples}")
    return sorted({int(i) for i in np.linspace(0, n - 1, int(max_samples)).round()})


#: the perceptual metrics scored next to PSNR and SSIM: key in every output → its name in messages
PERCEPTUAL = {"lpips": "LPIPS", "st_lpips": "ST-LPIPS"}


def _lpips_views(lpips, pred: torch.Tensor, target, ref_view: int) -> list[float]:
    """Per-view scores of ``pred`` against ``target`` (or, for ST-LPIPS, the target's cached features)."""
    vals = (lpips(pred, b_features=target) if isinstance(target, list) else lpips(pred, target)).tolist()
    vals[ref_view] = math.nan  # not computed into the means (DESIGN §4)
    return vals


def _unavailable(metric) -> str | None:
    """``None`` when ``metric`` can be scored, else why not."""
    return None if metric is not None and metric.available else (metric.reason if metric else "not requested")


def evaluate_split(
    ds,
    methods: Sequence[Method],
    models: Mapping,
    indices: Sequence[int],
    device: torch.device,
    lpips: LpipsMetric | None = None,
    log=print,
    st_lpips: StLpipsMetric | None = None,
    scenes=None,
) -> dict:
    """Score every method on the light fields ``indices`` of one split.

    PSNR and SSIM always; each perceptual metric (``lpips``, ``st_lpips``) when it is given and available. One that
    is missing or fails (e.g. on images too small for its pooling) is reported with its reason instead.

    Returns:
        ``{"rows": [per light field × method], "metrics": {method: metrics.json entry}, "lpips_reason": str|None,
        "st_lpips_reason": str|None}``.
    """
    rows: list[dict] = []
    per_view: dict[str, dict[str, list]] = {m.name: {"psnr": [], "ssim": []} for m in methods}
    scorers = {"lpips": lpips, "st_lpips": st_lpips}
    reasons = {key: _unavailable(metric) for key, metric in scorers.items()}
    ref_view = None
    needs_scene, scene_cache = any(m.needs_scene for m in methods), {}
    for k, i in enumerate(indices):
        item = ds[i]
        cam = item["camera"]
        ref_view = cam.reference_view
        scene = scenes(ds.manifest, item, scene_cache) if scenes is not None and needs_scene else None
        target = item["lightfield"].to(device).float() / 255.0
        preds = predict(item, methods, models, device, scene)
        refs = {key: target for key in scorers}  # ST-LPIPS: the target's features once for every method
        if reasons["st_lpips"] is None and min(target.shape[-2:]) >= STLPIPS_MIN_SIZE:
            refs["st_lpips"] = st_lpips.reference(target)
        for m in methods:
            s = lightfield_scores(preds[m.name]["out"], target, ref_view)
            row = {
                "split": ds.split,
                "method": m.name,
                "index": int(i),
                "volume_id": item["volume_id"],
                "tf_id": item["tf_id"],
                "psnr": s["psnr"]["mean"],  # None (JSON null, an empty CSV cell) when undefined: see reasons
                "ssim": s["ssim"]["mean"],
            }
            for key in ("psnr", "ssim"):
                if s[key]["mean"] is None:
                    row[f"{key}_reason"] = s[key]["reason"]
            check = preds[m.name].get("check")
            if check is not None and check.psnr is not None:  # the check beside the measurement (DESIGN §8)
                row |= {"check_psnr": check.psnr, "check_low": check.low, "check_high": check.high}
                if row["psnr"] is not None:
                    row["check_covered"] = bool(check.low <= row["psnr"] <= check.high)
            for key, metric in scorers.items():
                if reasons[key] is not None:
                    continue
                try:
                    row[key] = summarise(_lpips_views(metric, preds[m.name]["out"], refs[key], ref_view)).to_dict()[
                        "mean"
                    ]
                except Exception as exc:  # e.g. images too small for AlexNet's pooling
                    shape = tuple(target.shape[-2:])
                    reasons[key] = f"{PERCEPTUAL[key]} failed on {shape} images ({type(exc).__name__}: {exc})"
            rows.append(row)
            per_view[m.name]["psnr"].append(s["psnr"]["per_view"])
            per_view[m.name]["ssim"].append(s["ssim"]["per_view"])
        log(
            f"  {ds.split} {k + 1}/{len(indices)}: "
            + ", ".join(
                f"{r['method']} {score_text({'mean': r['psnr'], 'reason': r.get('psnr_reason')}, ' dB')}"
                for r in rows[-len(methods) :]
            )
        )
    metrics = {}
    for m in methods:
        mine = [r for r in rows if r["method"] == m.name]
        # a light field whose score is undefined is left out of the mean over light fields (and its reason kept)
        entry: dict = {
            key: summarise([r[key] for r in mine], reason=next((r[f"{key}_reason"] for r in mine
                                                              if r.get(f"{key}_reason")), None)).to_dict()
            for key in ("psnr", "ssim")
        }  # fmt: skip
        for key, reason in reasons.items():
            if reason is None:
                entry[key] = summarise([r[key] for r in mine]).to_dict()
            else:
                entry[key], entry[f"{key}_unavailable"] = None, reason
        entry["per_view"] = {
            k: _finite_or_none(np.mean(np.asarray(v, dtype=np.float64), axis=0)) for k, v in per_view[m.name].items()
        }
        entry["reference_view"] = ref_view
        checked = [r for r in mine if r.get("check_psnr") is not None]
        if checked:  # the check's estimate over the light fields, and how often its interval held the measurement
            entry["check"] = {
                **summarise([r["check_psnr"] for r in checked]).to_dict(),
                "covered": _mean_or_none([r["check_covered"] for r in checked if "check_covered" in r]),
            }
        metrics[m.name] = entry
    for key, reason in reasons.items():
        if reason is not None:
            for r in rows:
                r.pop(key, None)
    return {"rows": rows, "metrics": metrics, **{f"{key}_reason": reason for key, reason in reasons.items()}}


def _mean_or_none(values) -> float | None:
    return float(np.mean(values)) if values else None


def _finite_or_none(a: np.ndarray) -> list:
    """Floats with non-finite values (PSNR of an exactly reproduced view is +inf) as ``None`` (JSON null)."""
    return [float(x) if math.isfinite(x) else None for x in np.asarray(a, dtype=np.float64).reshape(-1)]


def _timings(cfg: Mapping, splits: Mapping, default_split: str, methods, models, device, log=print) -> dict:
    """The paper's Table 1 (:func:`lfnet.evaluation.timing.time_methods`) as ``cfg.timing`` asks, or why not.

    Raises:
        ValueError: when ``timing.split`` is not a split of the data set.
    """
    import hydra.utils

    from lfnet.evaluation.timing import time_methods

    t_cfg = cfg.get("timing") or {}
    if not t_cfg.get("enabled", True):
        return {"unavailable": "disabled (timing.enabled=false)"}
    t_split = t_cfg.get("split") or default_split
    if t_split not in splits:
        raise ValueError(f"timing.split {t_split!r} is not a split of the data set")
    log("timing (the paper's Table 1) ...")
    scenes = hydra.utils.instantiate(t_cfg["scenes"]) if t_cfg.get("scenes") else None
    return time_methods(
        splits[t_split],
        methods,
        models,
        pick_indices(len(splits[t_split]), int(t_cfg.get("samples", 1))),
        device,
        int(t_cfg.get("repeats", 3)),
        t_cfg.get("cnn_repeats"),
        t_cfg.get("size"),
        scenes=scenes,
        log=log,
    )


def _run_info(
    cfg: Mapping, root: Path, splits: Mapping, first, methods, evaluated, rank_by, lp, device, st=None
) -> dict:
    """``run.json``: the machine and commit (:func:`lfnet.evaluation.provenance.run_info`), the data set (described
    by ``first``, its first evaluated split), the methods, the light fields scored and the config."""
    from lfnet.dataset.info import summary
    from lfnet.evaluation.provenance import run_info

    return {
        "command": "lfnet-eval",
        **run_info(device),
        "data": {
            "root": str(root),
            "summary": summary(root),
            "family": first.manifest.get("family"),
            "preset": first.manifest.get("preset"),
            "grid": list(first.grid),
            "image_size": list(first.image_size),
            "heuristics": list(first.heuristics),
            "splits": {s: len(d) for s, d in splits.items()},
            "config_hash": first.manifest.get("config_hash"),
            "config": first.manifest["config"],
        },
        "methods": [m.to_dict() for m in methods],
        "evaluated": evaluated,
        "examples_ranked_by": rank_by,
        "lpips": {"available": lp.available, "reason": lp.reason},
        "st_lpips": {"available": st.available, "reason": st.reason} if st is not None else None,
        "config": dict(cfg),
    }


def evaluate(cfg: Mapping, out: Path, log=print) -> dict:
    """Score ``cfg.methods`` on the splits of the data set at ``cfg.data.root`` and write the outputs to ``out``.

    Writes ``metrics.json``, ``metrics.csv``, ``per_lightfield.csv``, ``timings.json``, ``run.json``,
    ``examples/{split}.npz`` and ``preview.png`` (see ``docs/evaluation.md``).

    Raises:
        ValueError, FileNotFoundError: bad methods or splits, a missing data set or checkpoint.
    """
    import hydra.utils

    from lfnet.dataset.info import preview
    from lfnet.dataset.reader import open_dataset
    from lfnet.evaluation.examples import save_examples
    from lfnet.evaluation.outputs import metrics_rows, write_csv

    # check the inputs (and build the models) before scoring anything
    device = torch.device(str(cfg.get("device", "cpu")))
    methods = parse_methods(list(cfg["methods"]), cfg.get("mask_checkpoint"))
    for m in methods:  # a bad learned-mask checkpoint fails before anything is scored
        if m.mask_checkpoint:
            mask_model(m.mask_checkpoint)
    root = Path(str(cfg["data"]["root"])).expanduser()
    splits = open_dataset(root)
    wanted = list(cfg.get("splits") or splits)
    unknown = [s for s in wanted if s not in splits]
    if unknown:
        raise ValueError(f"unknown split(s) {unknown}; the data set has {', '.join(splits)}")
    first = splits[wanted[0]]
    missing = sorted({m.heuristic for m in methods} - set(first.heuristics))
    if missing:
        raise ValueError(f"the data set has no Z-buffers for {missing}; it has {', '.join(first.heuristics)}")
    models = {m.name: build_model(m, first.grid, device) for m in methods}
    lp = LpipsMetric.create(device) if cfg.get("lpips", True) else LpipsMetric(None, "disabled (lpips=false)")
    if not lp.available:
        log(f"LPIPS unavailable: {lp.reason}")
    on = cfg.get("st_lpips", True)
    st = StLpipsMetric.create(device) if on else StLpipsMetric(None, "disabled (st_lpips=false)")
    if not st.available:
        log(f"ST-LPIPS unavailable: {st.reason}")
    ex_cfg = cfg.get("examples") or {}
    rank_by = ex_cfg.get("method") or next((m.name for m in methods if m.has_network), methods[0].name)
    if rank_by not in models:
        raise ValueError(f"examples.method {rank_by!r} is not one of the methods: {', '.join(models)}")

    t_cfg = cfg.get("timing") or {}
    scenes = hydra.utils.instantiate(t_cfg["scenes"]) if t_cfg.get("scenes") else None

    # score each split (metrics.json rewritten after each), then the tables of every split
    metrics, rows, evaluated = {}, [], {}
    for split in wanted:
        ds = splits[split]
        idx = pick_indices(len(ds), cfg.get("max_samples"))
        evaluated[split] = idx
        log(f"{split}: {len(idx)} of {len(ds)} light fields, {len(methods)} methods")
        res = evaluate_split(ds, methods, models, idx, device, lp, log=log, st_lpips=st, scenes=scenes)
        metrics[split] = res["metrics"]
        rows += res["rows"]
        save_examples(
            out / "examples" / f"{split}.npz",
            ds,
            methods,
            models,
            res["rows"],
            rank_by,
            list(ex_cfg.get("views", [0, -1])),
            device,
            scenes=scenes,
        )
        write_json(out / "metrics.json", metrics)  # nothing lost if interrupted
    write_csv(out / "metrics.csv", metrics_rows(metrics), ("split", "method", "metric", "mean", "std", "n"))
    cols = ["split", "method", "index", "volume_id", "tf_id", "psnr", "ssim", "check_psnr", "check_low", "check_high"]
    cols += [key for key, metric in (("lpips", lp), ("st_lpips", st)) if metric.available]
    write_csv(out / "per_lightfield.csv", rows, cols)

    # the paper's Table 1, then the provenance of everything above
    timings = _timings(cfg, splits, wanted[0], methods, models, device, log=log)
    write_json(out / "timings.json", timings)
    preview(root, out / "preview.png", samples=int(cfg.get("preview_samples", 4)))
    info = _run_info(cfg, root, splits, first, methods, evaluated, rank_by, lp, device, st)
    write_json(out / "run.json", info, default=str)
    for ds in splits.values():
        ds.close()
    return {"metrics": metrics, "timings": timings, "run": info}
