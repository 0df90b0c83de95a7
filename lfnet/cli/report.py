"""``lfnet-report``: ``report.md``, ``report.html`` and ``figures/*.png`` from an ``lfnet-eval`` folder.

A thin Hydra entry point over :func:`lfnet.report.build.build_report` (``conf/report.yaml``)::

    lfnet-report eval.dir=outputs/eval/2024-01-01/12-00-00 out=reports/head
"""

from __future__ import annotations

from omegaconf import DictConfig

from lfnet.config.hydra import run

__all__ = ["main", "report_cmd"]


def report_cmd(cfg: DictConfig) -> dict:
    """Build the report ``cfg`` describes; returns :func:`lfnet.report.build.build_report`'s summary."""
    from lfnet.config.hydra import output_dir
    from lfnet.report.build import build_report

    if not cfg.eval.get("dir"):
        raise ValueError("eval.dir is required: the folder an lfnet-eval run wrote")
    out = output_dir(cfg)
    ex = cfg.get("examples") or {}
    res = build_report(
        cfg.eval.dir,
        out,
        sweep_dir=cfg.sweep.get("dir"),
        bench=cfg.get("bench"),
        example_methods=list(ex["methods"]) if ex.get("methods") else None,
        gain=float(ex.get("gain", 4.0)),
        title=str(cfg.get("title", "lfnet evaluation report")),
    )
    print(f"wrote {res['markdown']}, {res['html']} and {len(res['figures'])} figures")
    return res


def main() -> None:
    """Console-script entry point."""
    run(report_cmd, "report")


if __name__ == "__main__":
    main()
