"""``lfnet-eval``: score synthesis methods per split of a data set; optionally the speed/accuracy sweep.

A thin Hydra entry point over :func:`lfnet.evaluation.run.run_evaluation` (``conf/eval.yaml``,
``docs/evaluation.md``)::

    lfnet-eval data.root=data/small/head max_samples=50 methods=[warp:two_layer,ckpt:runs/a/last.ckpt]
    lfnet-eval data.root=data/small/head sweep=true
"""

from __future__ import annotations

from lfnet.config.hydra import run
from lfnet.evaluation.run import run_evaluation as evaluate_cmd

__all__ = ["evaluate_cmd", "main"]


def main() -> None:
    """Console-script entry point."""
    run(evaluate_cmd, "eval")


if __name__ == "__main__":
    main()
