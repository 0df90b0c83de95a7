"""``lfnet-report``: ``report.md`` and a self-contained ``report.html`` from the files of an ``lfnet-eval`` run.

Every number comes from a file the run wrote (``run.json``, ``metrics.json``, ``per_lightfield.csv``,
``timings.json``, ``examples/*.npz``, ``preview.png``; optionally the sweep's ``sweep.json`` and a ``bench.json``);
the report states the machine, the device, the data-set config and the commit they came from. A part whose input
is missing is reported as such, never filled in. The sections are in :mod:`lfnet.report.sections`, the
Markdown/HTML rendering in :mod:`lfnet.report.markup`. See ``docs/evaluation.md``.
"""

from __future__ import annotations

from pathlib import Path

from lfnet.report import sections as sec
from lfnet.report.context import find_sweep as _find_sweep  # noqa: F401  (imported from here by tests/test_report.py)
from lfnet.report.markup import render_html, render_markdown
from lfnet.report.sections import SECTIONS  # noqa: F401  (imported from here by tests/test_report.py)

__all__ = ["build_report", "render_html", "render_markdown"]


def build_report(
    eval_dir: str | Path,
    out: str | Path,
    sweep_dir=None,
    bench=None,
    example_methods=None,
    gain: float = 4.0,
    title: str = "lfnet evaluation report",
) -> dict:
    """Write ``report.md``, ``report.html`` and ``figures/*.png`` into ``out``.

    Args:
        eval_dir: the ``lfnet-eval`` output folder.
        out: the report's folder.
        sweep_dir: the folder of the sweep's ``sweep.json`` (``None``: ``eval_dir/sweep`` or ``eval_dir``).
        bench: ``lfnet-bench``'s ``bench.json`` or its folder (``None``: no bench section).
        example_methods: the methods the example figures show (``None``: the ranking method and the first warp).
        gain: the amplification of error and residual images.
        title: the report's title.

    Returns:
        ``{"markdown": path, "html": path, "figures": [paths], "sections": [titles]}``.

    Raises:
        FileNotFoundError: when ``eval_dir`` holds no ``metrics.json`` / ``run.json``.
    """
    eval_dir, out = Path(str(eval_dir)).expanduser(), Path(str(out)).expanduser()
    ctx = sec.ReportContext.load(eval_dir, out / "figures")
    # in this order: the sections' order in the report, and the order the last one lists the files read in
    blocks: list[tuple] = [("h1", title)]
    blocks += sec.provenance_section(ctx)
    blocks += sec.data_set_section(ctx)
    blocks += sec.methods_section(ctx)
    blocks += sec.per_view_section(ctx)
    examples = sec.load_examples(ctx)
    blocks += sec.examples_section(ctx, examples, example_methods, gain)
    blocks += sec.residual_section(ctx, examples, gain)
    blocks += sec.timing_section(ctx, bench)
    blocks += sec.speed_accuracy_section(ctx, sweep_dir)
    blocks += sec.files_read_section(ctx)
    (out / "report.md").write_text(render_markdown(blocks))
    (out / "report.html").write_text(render_html(blocks, out, title))
    return {
        "markdown": out / "report.md",
        "html": out / "report.html",
        "figures": sorted(ctx.figs.glob("*.png")),
        "sections": [b[1] for b in blocks if b[0] == "h2"],
    }
