"""Scoring synthesis methods on the splits of a data set (``lfnet-eval``; ``docs/evaluation.md``).

A *method* turns a data-set sample (the stored reference view, its Z-buffers and the camera) into a light field:
warping alone with one depth heuristic, optionally with fixed-point refinement, optionally followed by a residual
network (a trained checkpoint or an untrained/identity network). Every method is scored against the stored,
ray-cast light field with :mod:`lfnet.metrics` — means and standard deviations over light fields of the per-light-
field mean over views, **excluding the reference view** (DESIGN §4); per-view arrays are means over light fields
in grid order. The timing of the paper's Table 1 for each method is in :mod:`lfnet.eval_timing`.

Method specs (strings; a dict with the fields of :class:`Method` does the same)::

    warp:two_layer            warping with the two_layer Z-buffer
    warp:threshold+refine2    ... with two fixed-point refinement steps
    ckpt:PATH                 a trained network (lfnet.models.load_network) after the two_layer warp
    ckpt:PATH+threshold       ... after the threshold warp
    model:lfnet.models.Identity   a network class built untrained for the data set's grid
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lfnet.disparity import zbuffer_to_disparity
from lfnet.metrics import LpipsMetric, lightfield_scores, summarise
from lfnet.render import HEURISTICS
from lfnet.warp import warp_light_field

__all__ = [
    "Method",
    "build_model",
    "evaluate",
    "evaluate_split",
    "parse_method",
    "parse_methods",
    "pick_indices",
    "predict",
]


@dataclass(frozen=True)
class Method:
    """One synthesis method.

    Attributes:
        name: the label used in every output file.
        heuristic: the depth heuristic whose Z-buffer drives the warp.
        refine_steps: fixed-point refinement steps of the warp (0: the paper's single read).
        checkpoint: a trained network's file (read with ``lfnet.models.load_network``).
        model: a network class path or a Hydra node (``_target_``) built untrained; ``grid`` is filled in.
    """

    name: str
    heuristic: str = "two_layer"
    refine_steps: int = 0
    checkpoint: str | None = None
    model: object = None

    @property
    def kind(self) -> str:
        """``"warp"``, ``"ckpt"`` or ``"model"``."""
        return "ckpt" if self.checkpoint else ("model" if self.model else "warp")

    @property
    def has_network(self) -> bool:
        return self.kind != "warp"

    @property
    def warp_key(self) -> tuple[str, int]:
        return self.heuristic, self.refine_steps

    def to_dict(self) -> dict:
        model = self.model if isinstance(self.model, str | type(None)) else dict(self.model)
        return {
            "name": self.name,
            "kind": self.kind,
            "heuristic": self.heuristic,
            "refine_steps": self.refine_steps,
            "checkpoint": self.checkpoint,
            "model": model,
        }


def _check_method(m: Method) -> Method:
    if m.heuristic not in HEURISTICS:
        raise ValueError(f"method {m.name!r}: unknown depth heuristic {m.heuristic!r}; known: {', '.join(HEURISTICS)}")
    if m.refine_steps < 0:
        raise ValueError(f"method {m.name!r}: refine_steps must be >= 0; got {m.refine_steps}")
    if m.checkpoint and m.model:
        raise ValueError(f"method {m.name!r}: give either checkpoint or model, not both")
    return m


def parse_method(spec) -> Method:
    """A :class:`Method` from a spec string (module docstring) or a mapping of its fields.

    >>> parse_method("warp:threshold+refine2")
    Method(name='warp:threshold+refine2', heuristic='threshold', refine_steps=2, checkpoint=None, model=None)
    """
    if isinstance(spec, Mapping):
        d = dict(spec)
        unknown = set(d) - {"name", "heuristic", "refine_steps", "checkpoint", "model"}
        if unknown:
            raise ValueError(f"method {d}: unknown keys {sorted(unknown)}")
        if "name" not in d:
            raise ValueError(f"method {d}: a method given as a mapping needs a 'name'")
        d["refine_steps"] = int(d.get("refine_steps", 0))
        return _check_method(Method(**d))
    s = str(spec)
    kind, sep, rest = s.partition(":")
    if not sep or kind not in ("warp", "ckpt", "model") or not rest:
        raise ValueError(
            f"bad method {s!r}; expected warp:HEURISTIC[+refineN], ckpt:PATH[+HEURISTIC][+refineN] "
            "or model:CLASS[+HEURISTIC]"
        )
    first, *mods = rest.split("+")
    heuristic, refine = ("two_layer", 0) if kind != "warp" else (first, 0)
    for mod in mods:
        if mod.startswith("refine") and mod[6:].isdigit():
            refine = int(mod[6:])
        elif mod in HEURISTICS and kind != "warp":
            heuristic = mod
        else:
            raise ValueError(f"method {s!r}: cannot read {mod!r} (expected refineN or a depth heuristic)")
    if kind == "warp":
        return _check_method(Method(s, heuristic, refine))
    if kind == "ckpt":
        name = "ckpt:" + "+".join([Path(first).stem, *mods])
        return _check_method(Method(name, heuristic, refine, checkpoint=first))
    name = "model:" + "+".join([first.rsplit(".", 1)[-1], *mods])
    return _check_method(Method(name, heuristic, refine, model=first))


def parse_methods(specs: Sequence) -> list[Method]:
    """Parse a list of specs; repeated names get ``#2``, ``#3`` … appended (``run.json`` maps them to files)."""
    if not specs:
        raise ValueError("no methods to evaluate: set methods=[warp:two_layer, ...]")
    out, seen = [], {}
    for spec in specs:
        m = parse_method(spec)
        n = seen.get(m.name, 0) + 1
        seen[m.name] = n
        if n > 1:
            m = Method(f"{m.name}#{n}", m.heuristic, m.refine_steps, m.checkpoint, m.model)
        out.append(m)
    return out


def build_model(method: Method, grid: tuple[int, int], device: torch.device | str = "cpu") -> torch.nn.Module | None:
    """The method's network on ``device`` in eval mode (``None`` for warping alone).

    Raises:
        ValueError: when the network was built for another grid than the data set's.
        FileNotFoundError: for a missing checkpoint.
    """
    if method.kind == "warp":
        return None
    if method.kind == "ckpt":
        path = Path(method.checkpoint).expanduser()
        if not path.is_file():
            raise FileNotFoundError(f"method {method.name!r}: checkpoint {path} does not exist")
        from lfnet.models import load_network

        net = load_network(str(path), map_location=device)
    else:
        import hydra.utils

        node = method.model
        if isinstance(node, str):
            net = hydra.utils.get_class(node)(grid=tuple(grid))
        else:
            net = hydra.utils.instantiate({**dict(node), "grid": list(grid)})
    net_grid = tuple(int(g) for g in getattr(net, "grid", grid))
    if net_grid != tuple(grid):
        raise ValueError(
            f"method {method.name!r}: the network is for a {net_grid} grid; the data set has {tuple(grid)}"
        )
    return net.to(device).eval()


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


@torch.no_grad()
def predict(
    item: Mapping, methods: Sequence[Method], models: Mapping[str, torch.nn.Module | None], device: torch.device
) -> dict[str, dict[str, torch.Tensor]]:
    """Run every method on one data-set item.

    Args:
        item: a :class:`lfnet.dataset.LightFieldDataset` item (uint8 light field, Z-buffers, camera).

    Returns:
        method name → ``{"out": [V, 3, H, W], "warped": [V, 3, H, W]}`` (floats in [0, 1], on ``device``).
        Warps are shared by methods with the same heuristic and refinement.
    """
    camera = item["camera"]
    target = item["lightfield"].to(device).float() / 255.0
    ref = target[camera.reference_view][None]
    warps: dict[tuple[str, int], tuple[torch.Tensor, torch.Tensor]] = {}
    out = {}
    for m in methods:
        if m.warp_key not in warps:
            disp = zbuffer_to_disparity(item["depth"][m.heuristic].to(device), camera).float()[None]
            w = warp_light_field(
                ref, disp, grid=camera.grid, ref_index=camera.reference_index, refine_steps=m.refine_steps
            )
            warps[m.warp_key] = (w, disp)
        warped, disp = warps[m.warp_key]
        model = models.get(m.name)
        if model is None:
            pred = warped
        else:
            from lfnet.models import apply_residual

            pred = apply_residual(warped, model(warped, disp))
        out[m.name] = {"out": pred[0], "warped": warped[0]}
    return out


def _lpips_views(lpips: LpipsMetric, pred: torch.Tensor, target: torch.Tensor, ref_view: int) -> list[float]:
    vals = lpips(pred, target).tolist()
    vals[ref_view] = math.nan  # not computed into the means (DESIGN §4)
    return vals


def evaluate_split(
    ds,
    methods: Sequence[Method],
    models: Mapping,
    indices: Sequence[int],
    device: torch.device,
    lpips: LpipsMetric | None = None,
    log=print,
) -> dict:
    """Score every method on the light fields ``indices`` of one split.

    Returns:
        ``{"rows": [per light field × method], "metrics": {method: metrics.json entry}, "lpips_reason": str|None}``.
    """
    rows: list[dict] = []
    per_view: dict[str, dict[str, list]] = {m.name: {"psnr": [], "ssim": []} for m in methods}
    lpips_reason = None if lpips is not None and lpips.available else (lpips.reason if lpips else "not requested")
    ref_view = None
    for k, i in enumerate(indices):
        item = ds[i]
        cam = item["camera"]
        ref_view = cam.reference_view
        target = item["lightfield"].to(device).float() / 255.0
        preds = predict(item, methods, models, device)
        for m in methods:
            s = lightfield_scores(preds[m.name]["out"], target, ref_view)
            row = {
                "split": ds.split,
                "method": m.name,
                "index": int(i),
                "volume_id": item["volume_id"],
                "tf_id": item["tf_id"],
                "psnr": s["psnr"]["mean"],
                "ssim": s["ssim"]["mean"],
            }
            if lpips_reason is None:
                try:
                    lp = _lpips_views(lpips, preds[m.name]["out"], target, ref_view)
                    row["lpips"] = summarise(lp).mean
                except Exception as exc:  # e.g. images too small for AlexNet's pooling
                    lpips_reason = f"LPIPS failed on {tuple(target.shape[-2:])} images ({type(exc).__name__}: {exc})"
            rows.append(row)
            per_view[m.name]["psnr"].append(s["psnr"]["per_view"])
            per_view[m.name]["ssim"].append(s["ssim"]["per_view"])
        log(
            f"  {ds.split} {k + 1}/{len(indices)}: "
            + ", ".join(f"{r['method']} {r['psnr']:.2f} dB" for r in rows[-len(methods) :])
        )
    metrics = {}
    for m in methods:
        mine = [r for r in rows if r["method"] == m.name]
        entry: dict = {key: summarise([r[key] for r in mine]).to_dict() for key in ("psnr", "ssim")}
        if lpips_reason is None:
            entry["lpips"] = summarise([r["lpips"] for r in mine]).to_dict()
        else:
            entry["lpips"], entry["lpips_unavailable"] = None, lpips_reason
        entry["per_view"] = {
            k: _finite_or_none(np.mean(np.asarray(v, dtype=np.float64), axis=0)) for k, v in per_view[m.name].items()
        }
        entry["reference_view"] = ref_view
        metrics[m.name] = entry
    if lpips_reason is not None:
        for r in rows:
            r.pop("lpips", None)
    return {"rows": rows, "metrics": metrics, "lpips_reason": lpips_reason}


def _finite_or_none(a: np.ndarray) -> list:
    """Floats with non-finite values (PSNR of an exactly reproduced view is +inf) as ``None`` (JSON null)."""
    return [float(x) if math.isfinite(x) else None for x in np.asarray(a, dtype=np.float64).reshape(-1)]


def evaluate(cfg: Mapping, out: Path, log=print) -> dict:
    """Score ``cfg.methods`` on the splits of the data set at ``cfg.data.root`` and write the outputs to ``out``.

    Writes ``metrics.json``, ``metrics.csv``, ``per_lightfield.csv``, ``timings.json``, ``run.json``,
    ``examples/{split}.npz`` and ``preview.png`` (see ``docs/evaluation.md``).

    Raises:
        ValueError, FileNotFoundError: bad methods or splits, a missing data set or checkpoint.
    """
    import json

    from data_gen.info import preview, summary
    from lfnet.dataset import open_dataset
    from lfnet.eval_outputs import metrics_rows, run_info, save_examples, write_csv
    from lfnet.eval_timing import time_methods

    device = torch.device(str(cfg.get("device", "cpu")))
    methods = parse_methods(list(cfg["methods"]))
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
    ex_cfg = cfg.get("examples") or {}
    rank_by = ex_cfg.get("method") or next((m.name for m in methods if m.has_network), methods[0].name)
    if rank_by not in models:
        raise ValueError(f"examples.method {rank_by!r} is not one of the methods: {', '.join(models)}")

    metrics, rows, evaluated = {}, [], {}
    for split in wanted:
        ds = splits[split]
        idx = pick_indices(len(ds), cfg.get("max_samples"))
        evaluated[split] = idx
        log(f"{split}: {len(idx)} of {len(ds)} light fields, {len(methods)} methods")
        res = evaluate_split(ds, methods, models, idx, device, lp, log=log)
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
        )
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))  # nothing lost if interrupted
    write_csv(out / "metrics.csv", metrics_rows(metrics), ("split", "method", "metric", "mean", "std", "n"))
    cols = ["split", "method", "index", "volume_id", "tf_id", "psnr", "ssim"] + (["lpips"] if lp.available else [])
    write_csv(out / "per_lightfield.csv", rows, cols)

    t_cfg = cfg.get("timing") or {}
    if t_cfg.get("enabled", True):
        t_split = t_cfg.get("split") or wanted[0]
        if t_split not in splits:
            raise ValueError(f"timing.split {t_split!r} is not a split of the data set")
        log("timing (the paper's Table 1) ...")
        timings = time_methods(
            splits[t_split],
            methods,
            models,
            pick_indices(len(splits[t_split]), int(t_cfg.get("samples", 1))),
            device,
            int(t_cfg.get("repeats", 3)),
            t_cfg.get("cnn_repeats"),
            t_cfg.get("size"),
            log=log,
        )
    else:
        timings = {"unavailable": "disabled (timing.enabled=false)"}
    (out / "timings.json").write_text(json.dumps(timings, indent=2))
    preview(root, out / "preview.png", samples=int(cfg.get("preview_samples", 4)))
    info = {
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
        "config": dict(cfg),
    }
    (out / "run.json").write_text(json.dumps(info, indent=2, default=str))
    for ds in splits.values():
        ds.close()
    return {"metrics": metrics, "timings": timings, "run": info}
