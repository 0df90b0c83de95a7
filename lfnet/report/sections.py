"""The sections of ``lfnet-report``, one function each, returning the section's blocks (:mod:`lfnet.report.markup`).

Every section reads its inputs from the evaluation folder through a :class:`~lfnet.report.context.ReportContext`
(:mod:`lfnet.report.context`), which notes each file read (the last section lists them), and writes its figures into
the context's figure folder. A section whose input is missing says so instead of showing anything.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from lfnet.report import figures as rf
from lfnet.report.context import ReportContext, find_sweep
from lfnet.report.tables import residual_blocks, seed_groups, seed_spread, verdict_blocks

__all__ = [
    "SECTIONS",
    "ReportContext",
    "data_set_section",
    "examples_section",
    "files_read_section",
    "load_examples",
    "methods_section",
    "per_view_section",
    "provenance_section",
    "residual_section",
    "speed_accuracy_section",
    "timing_section",
]

SECTIONS = (
    "Provenance",
    "Data set",
    "Methods × splits",
    "Does the CNN beat warping alone?",
    "Per-view quality",
    "Examples",
    "CNN residual",
    "Timing",
    "Speed/accuracy trade",
)


def _f(x, fmt: str = ".2f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, fmt)


def _summary_cell(s: Mapping | None, fmt: str) -> str:
    return "n/a" if s is None else f"{_f(s['mean'], fmt)} ± {_f(s['std'], fmt)} (n={s['n']})"


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _commit(env: Mapping) -> str:
    return f"{env.get('commit') or 'unknown'}{' (uncommitted changes)' if env.get('dirty') else ''}"


# ---------------------------------------------------------------------------------------------------- sections
def provenance_section(ctx: ReportContext) -> list[tuple]:
    """Where the numbers come from: machine, device, software, commit, data set, methods, LPIPS and ST-LPIPS."""
    env, data = ctx.run, ctx.run["data"]
    rows = [
        ["evaluation run", f"{env['created']} on {env['host']} ({env['platform']})"],
        [
            "device",
            f"{env['device']} — CPU {env.get('cpu')}, {env.get('cpu_count')} cores, torch threads "
            f"{env.get('threads')}, numba threads {env.get('numba_threads')}, load {env.get('load_average')}",
        ],
        ["software", f"torch {env.get('torch')}, Python {env.get('python')}"],
        ["commit", _commit(env)],
        [
            "data set",
            f"{data['root']} (family {data['family']}, preset {data['preset']}, "
            f"config hash {str(data['config_hash'])[:12]})",
        ],
        ["methods", ", ".join(ctx.methods)],
        ["evaluated", ", ".join(f"{s}: {len(i)}" for s, i in env["evaluated"].items())],
        ["LPIPS", "available" if env["lpips"]["available"] else f"unavailable: {env['lpips']['reason']}"],
        ["ST-LPIPS (alex)", _availability(env.get("st_lpips"))],
    ]
    return [
        ("h2", "Provenance"),
        ("table", ["item", "value"], rows),
        ("details", "the data set's generating config", json.dumps(data["config"], indent=1)),
    ]


def data_set_section(ctx: ReportContext) -> list[tuple]:
    """The data set's summary and the evaluation's preview of reference views (copied into the figures)."""
    blocks: list[tuple] = [("h2", "Data set"), ("pre", ctx.run["data"]["summary"])]
    src = ctx.eval_dir / "preview.png"
    if not src.is_file():
        return [*blocks, ("p", "No preview.png in the evaluation folder.")]
    (ctx.figs / "preview.png").write_bytes(ctx.mark(src).read_bytes())
    caption = "Reference views of samples of each split (cf. the paper's Fig. 2)"
    return [*blocks, ("img", "figures/preview.png", caption)]


def _lowest_rows(per_lf: list[dict], splits: list[str], method: str, n: int = 3) -> list[list]:
    """The ``n`` light fields of each split on which ``method`` scores the lowest PSNR, as table rows."""
    rows = []
    for s in splits:
        mine = sorted((r for r in per_lf if r["split"] == s and r["method"] == method), key=lambda r: float(r["psnr"]))
        rows += [
            [s, r["index"], r["volume_id"], r["tf_id"], _f(float(r["psnr"])), _f(float(r["ssim"]), ".4f")]
            for r in mine[:n]
        ]
    return rows


def _availability(entry: Mapping | None) -> str:
    """``run.json``'s note on a perceptual metric (``None``: the run predates it)."""
    if entry is None:
        return "not scored (run.json has no entry: an evaluation from before ST-LPIPS)"
    return "available" if entry["available"] else f"unavailable: {entry['reason']}"


#: the metrics of the methods table: key in metrics.json, label, format; the perceptual ones only where scored
METRIC_ROWS = (("psnr", "PSNR", ".2f"), ("ssim", "SSIM", ".4f"), ("lpips", "LPIPS", ".4f"),
               ("st_lpips", "ST-LPIPS (alex)", ".4f"))  # fmt: skip


def _seed_cell(entries: list[Mapping], key: str, fmt: str) -> str:
    """Mean ± spread over seeds of the per-seed means of ``key`` (``n/a`` when a seed lacks it)."""
    vals = [e.get(key) for e in entries]
    if not vals or any(v is None for v in vals):
        return "n/a"
    mean, spread = seed_spread([v["mean"] for v in vals])
    return f"{_f(mean, fmt)} ± {_f(spread, fmt)} over seeds (seeds={len(vals)})"


def methods_section(ctx: ReportContext) -> list[tuple]:
    """Methods × splits: the summary table, the lowest-scoring light fields and whether each CNN beats its warp.

    Networks whose names differ only by a seed suffix (``_s<seed>``) also get one row per metric with the mean
    over seeds ± the sample standard deviation over seeds of their means.
    """
    metrics, splits = ctx.metrics, ctx.splits
    scored = {k for s in metrics for e in metrics[s].values() for k, v in e.items() if v is not None}
    shown = [(k, label, fmt) for k, label, fmt in METRIC_ROWS if k in ("psnr", "ssim") or k in scored]
    rows = []
    for m in ctx.methods:
        for key, label, fmt in shown:
            rows.append([m, label, *[_summary_cell(metrics[s][m].get(key), fmt) for s in splits]])
    for group, members in seed_groups(ctx.methods).items():
        for key, label, fmt in shown:
            cells = [_seed_cell([metrics[s][n] for n in members if n in metrics[s]], key, fmt) for s in splits]
            rows.append([group, label, *cells])
    blocks: list[tuple] = [
        ("h2", "Methods × splits"),
        (
            "p",
            "Mean ± standard deviation over light fields of the mean over "
            "views, the reference view excluded; n = light fields. Rows named …_s{…} are several seeds of one "
            "network: the mean over seeds of their means ± the sample standard deviation over seeds.",
        ),
        ("table", ["method", "metric", *splits], rows),
    ]
    for key, label in (("lpips", "LPIPS"), ("st_lpips", "ST-LPIPS")):
        why = {e.get(f"{key}_unavailable") for s in splits for e in metrics[s].values() if e.get(f"{key}_unavailable")}
        blocks += [("p", f"{label} n/a: {r}") for r in sorted(why)]
    per_lf = ctx.read_csv(ctx.eval_dir / "per_lightfield.csv")  # only this section uses the rows
    rank_by = ctx.run.get("examples_ranked_by", ctx.methods[0])
    blocks += [
        ("h3", f"Lowest-scoring light fields ({rank_by}; all rows in per_lightfield.csv)"),
        ("table", ["split", "index", "volume", "TF", "PSNR", "SSIM"], _lowest_rows(per_lf, splits, rank_by)),
    ]
    return blocks + verdict_blocks(splits, metrics, per_lf, ctx.diff_to)


def per_view_section(ctx: ReportContext) -> list[tuple]:
    """Heat maps of SSIM and PSNR per view and split, and of the change each network makes over its warp."""
    blocks: list[tuple] = [("h2", "Per-view quality")]
    for s in ctx.splits:
        m = ctx.metrics[s]
        p = rf.view_heatmaps(m, ctx.grid, ctx.figs / f"heatmap_{s}.png", title=f"{s}: mean SSIM and PSNR per view")
        blocks.append(("img", f"figures/{p.name}", f"{s}: SSIM and PSNR per angular position (reference framed)"))
        if ctx.diff_to:
            change = f"{s}: the change the network makes over its warp"
            p = rf.view_heatmaps(m, ctx.grid, ctx.figs / f"heatmap_change_{s}.png", title=change, diff_to=ctx.diff_to)
            blocks.append(
                ("img", f"figures/{p.name}", f"{s}: SSIM and PSNR of network − its warp per view (cf. Fig. 3)")
            )
    if not ctx.diff_to:
        blocks.append(("p", "No network method with a matching warp-only method: no SSIM-change map (Fig. 3)."))
    return blocks


def load_examples(ctx: ReportContext) -> dict[str, dict | None]:
    """Each split's ``examples/{split}.npz`` (``meta`` decoded), ``None`` where the file is missing."""
    loaded: dict[str, dict | None] = {}
    for s in ctx.splits:
        path = ctx.eval_dir / "examples" / f"{s}.npz"
        if not path.is_file():
            loaded[s] = None
            continue
        with np.load(ctx.mark(path)) as z:
            ex = {k: z[k] for k in z.files}
        ex["meta"] = json.loads(str(ex["meta"]))
        loaded[s] = ex
    return loaded


def examples_section(ctx: ReportContext, examples: Mapping, show=None, gain: float = 4.0) -> list[tuple]:
    """One figure of example light fields per split.

    Args:
        ctx: the report's context.
        examples: :func:`load_examples`'s result.
        show: the methods to show (``None``: the method the examples are ranked by and the first warp).
        gain: the amplification of the error images.
    """
    blocks: list[tuple] = [("h2", "Examples")]
    warps = [m for m in ctx.methods if ctx.kinds[m]["kind"] == "warp"][:1]
    for s, ex in examples.items():
        if ex is None:
            blocks.append(("p", f"{s}: no examples file."))
            continue
        meta = ex["meta"]
        methods = list(show or dict.fromkeys([meta["rank_by"], *warps]))
        p = rf.examples_figure(ex, ctx.figs / f"examples_{s}.png", methods, 0, gain)
        caption = (f"{s}: {' / '.join(meta['labels'])} light fields (ranked by {meta['rank_by']}'s "
                   f"PSNR), view {meta['views'][0]} (cf. Figs. 5–6)")  # fmt: skip
        blocks.append(("img", f"figures/{p.name}", caption))
    return blocks


def residual_section(ctx: ReportContext, examples: Mapping, gain: float = 4.0) -> list[tuple]:
    """The residual each network adds (from the examples) and ``residuals.json``'s table when it exists."""
    blocks: list[tuple] = [("h2", "CNN residual")]
    nets = [m for m in ctx.methods if ctx.kinds[m]["kind"] != "warp"]
    loaded = {s: ex for s, ex in examples.items() if ex is not None}
    for m in nets if loaded else []:
        p = rf.residual_figure(loaded, ctx.figs / f"residual_{_slug(m)}.png", m, -1, gain)
        blocks.append(("img", f"figures/{p.name}", f"the residual {m} adds, one light field per split (cf. Fig. 4d)"))
    if not nets:
        blocks.append(("p", "No network method was evaluated: there is no residual to show."))
    return blocks + residual_blocks(ctx.load_json(ctx.eval_dir / "residuals.json"))


def _stage_table(ctx: ReportContext, timings: Mapping) -> list[tuple]:
    """The paper's Table 1 from ``timings.json``: median ms per stage and method, with its figure."""
    cols = ["render_reference", "depth_heuristic", "disparity", "warp", "cnn", "total", "full_render"]
    rows = [[m, *[_f(t[c], ".1f") for c in cols], _f(t["speedup"], ".1f") + "×"] for m, t in timings["methods"].items()]
    sizes = sorted({tuple(x["size"]) for x in timings["samples"]})
    p = rf.timing_figure(timings, ctx.figs / "timings.png")
    return [
        (
            "p",
            f"Median ms over {timings['repeats']} calls per stage (the paper's Table 1), mean over "
            f"{len(timings['samples'])} re-rendered sample(s) of {timings['samples'][0]['split']} at "
            f"{', '.join(f'{w}×{h}' for h, w in sizes)} px, {timings['grid'][0]}×{timings['grid'][1]} views, "
            f"device {timings['device']}, render backend {timings['backend']}; full_render ray-casts every "
            "view with the same settings in the same run; speed-up = full_render / total.",
        ),
        ("table", ["method", *cols, "speed-up"], rows),
        ("img", f"figures/{p.name}", "stage times per method and the full ray-cast light field"),
    ]


def _bench_blocks(ctx: ReportContext, bench) -> list[tuple]:
    """``lfnet-bench``'s ``bench.json`` (``bench``: the file or its folder) as a table; nothing when not asked."""
    path = Path(str(bench)).expanduser() if bench else None
    if path is not None and path.is_dir():
        path = path / "bench.json"
    b = ctx.load_json(path) if path else None
    if path and b is None:
        return [("p", f"bench.json not found at {path}.")]
    if not b:
        return []
    rows = [
        *[[f"{k} (ms)", _f(v, ".1f")] for k, v in b.get("stages_ms", {}).items()],
        ["speed-up without CNN", _f(b.get("speedup_no_cnn"), ".1f")],
        ["device", str(b.get("device"))],
        ["config", json.dumps(b.get("config"))],
        ["speed-up vs VTK", _f(b.get("speedup_vs_vtk"), ".1f")],
    ]
    return [("h3", f"lfnet-bench ({path})"), ("table", ["quantity", "value"], rows)]


def timing_section(ctx: ReportContext, bench=None) -> list[tuple]:
    """Stage times of each method (``timings.json``) and, when given, ``lfnet-bench``'s ``bench.json``."""
    blocks: list[tuple] = [("h2", "Timing")]
    timings = ctx.load_json(ctx.eval_dir / "timings.json")
    if not timings or "unavailable" in timings:
        blocks.append(("p", f"Timing unavailable: {(timings or {}).get('unavailable', 'no timings.json')}"))
    else:
        blocks += _stage_table(ctx, timings)
    return blocks + _bench_blocks(ctx, bench)


def _recommendation(rec: Mapping) -> str:
    """The sweep's recommended default, the rule that chose it, and ray-casting points that beat it."""
    if rec.get("index") is not None:
        chosen = (
            f" ({_f(rec.get('time_ms'), '.1f')} ms, {_f(rec.get('psnr'))} dB; best synthesis PSNR "
            f"{_f(rec.get('best_psnr'))} dB)."
        )
    else:
        chosen = f": {rec.get('reason')}."
    faster = rec.get("raycast_points_faster_and_better")
    return (
        f"Recommended default — rule: {rec['rule']}: **{rec.get('label', 'none')}**"
        + chosen
        + (f" Ray-casting points faster *and* better: {', '.join(faster)}." if faster else "")
    )


def speed_accuracy_section(ctx: ReportContext, sweep_dir=None) -> list[tuple]:
    """The speed/accuracy sweep (``sweep.json`` in ``sweep_dir``, else in the evaluation folder or its ``sweep/``)."""
    blocks: list[tuple] = [("h2", "Speed/accuracy trade")]
    sweep_json = find_sweep(ctx.eval_dir, sweep_dir)
    if sweep_json is None:
        blocks.append(
            (
                "p",
                "The sweep was not run (no sweep.json found): run `lfnet-eval sweep=true` or "
                "`python scripts/sweep.py`.",
            )
        )
        return blocks
    # imported here: lfnet.evaluation.sweep loads the renderer and the synthesis pipeline, needed only for a sweep
    from lfnet.evaluation.sweep import sweep_table
    from lfnet.evaluation.sweep_figure import speed_accuracy_plot

    sw = json.loads(ctx.mark(sweep_json).read_text())
    p = speed_accuracy_plot(sw, ctx.figs / "speed_accuracy.png")
    e = sw["environment"]
    scenes = ", ".join(
        f"{s['name']} ({s['volume']} {'×'.join(map(str, s['shape']))}, TF {s['tf']})" for s in sw["scenes"]
    )
    blocks += [
        (
            "p",
            f"From {sweep_json} ({e['created']}, {e['host']}, device {e['device']}, "
            f"load average {e.get('load_average')}, commit {_commit(e)}; took "
            f"{sw['wall_s']:.0f} s). Scenes: {scenes}. Exact light field: {json.dumps(sw['exact'])}. "
            f"Time: median of at least {sw['repeats']} calls after a warm-up (more for fast points, until "
            f"{sw.get('min_time_s', 0):g} s; {sw['cnn_repeats']} for CNN points, {sw.get('raycast_repeats', 1)} "
            "for ray-casting).",
        ),
        ("img", f"figures/{p.name}", "time (log) vs PSNR; dashed: Pareto front; star: recommended"),
        ("raw_md", sweep_table(sw)),
        ("p", _recommendation(sw["recommendation"])),
        (
            "p",
            "CNN points without a checkpoint are untrained networks: their time is real, their PSNR "
            "is meaningless and reported as n/a.",
        ),
    ]
    return blocks


def files_read_section(ctx: ReportContext) -> list[tuple]:
    """Every input file the sections read, once each, with its size (call it last)."""
    read = list(dict.fromkeys(ctx.read))
    return [("h2", "Files read"), ("pre", "\n".join(f"{p} ({p.stat().st_size} bytes)" for p in read))]
