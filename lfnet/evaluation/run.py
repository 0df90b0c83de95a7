"""What ``lfnet-eval`` does, as one library call: score the methods on a data set and/or run the sweep."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from omegaconf import OmegaConf

from lfnet.config.hydra import output_dir
from lfnet.evaluation.scoring import evaluate
from lfnet.evaluation.sweep import run_sweep

__all__ = ["run_evaluation"]


def run_evaluation(cfg: Mapping) -> dict:
    """Run the evaluation and/or the sweep that ``cfg`` asks for; returns what they returned."""
    out = output_dir(cfg)
    plain = OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg)
    plain.pop("hydra", None)
    result: dict = {}
    sweep = plain.get("speed_accuracy") or {}
    if not plain["data"].get("root") and not plain.get("sweep"):
        raise ValueError("nothing to do: set data.root=DIR (a data set's folder) and/or sweep=true")
    if plain["data"].get("root"):
        result["evaluation"] = evaluate(plain, out)
        print(f"wrote {out} (metrics.json, metrics.csv, per_lightfield.csv, timings.json, run.json, examples/)")
    if plain.get("sweep"):
        result["sweep"] = run_sweep(sweep, Path(sweep.get("out") or out / "sweep"), device=plain.get("device"))
    return result
