"""``lfnet-eval``: score synthesis methods per split of a data set; optionally the speed/accuracy sweep.

A thin Hydra entry point over :func:`lfnet.evaluation.evaluate` and :func:`lfnet.sweep.run_sweep`
(``conf/eval.yaml``, ``docs/evaluation.md``)::

    lfnet-eval data.root=data/small/head max_samples=50 methods=[warp:two_layer,ckpt:runs/a/last.ckpt]
    lfnet-eval data.root=data/small/head sweep=true
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from lfnet.cli._hydra import run

__all__ = ["evaluate_cmd", "main"]


def evaluate_cmd(cfg: DictConfig) -> dict:
    """Run the evaluation and/or the sweep that ``cfg`` asks for; returns what they returned."""
    from lfnet.cli._hydra import output_dir
    from lfnet.evaluation import evaluate

    out = output_dir(cfg)
    plain = OmegaConf.to_container(cfg, resolve=True)
    plain.pop("hydra", None)
    result: dict = {}
    sweep = plain.get("speed_accuracy") or {}
    if not plain["data"].get("root") and not plain.get("sweep"):
        raise ValueError("nothing to do: set data.root=DIR (a data set's folder) and/or sweep=true")
    if plain["data"].get("root"):
        result["evaluation"] = evaluate(plain, out)
        print(f"wrote {out} (metrics.json, metrics.csv, per_lightfield.csv, timings.json, run.json, examples/)")
    if plain.get("sweep"):
        from lfnet.sweep import run_sweep

        result["sweep"] = run_sweep(sweep, Path(sweep.get("out") or out / "sweep"), device=plain.get("device"))
    return result


def main() -> None:
    """Console-script entry point."""
    run(evaluate_cmd, "eval")


if __name__ == "__main__":
    main()
