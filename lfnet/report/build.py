"""``lfnet-report``: ``report.md`` and a self-contained ``report.html`` from the files of an ``lfnet-eval`` run.

Every number comes from a file the run wrote (``run.json``, ``metrics.json``, ``per_lightfield.csv``,
``timings.json``, ``examples/*.npz``, ``preview.png``; optionally the sweep's ``sweep.json`` and a ``bench.json``);
the report states the machine, the device, the data-set config and the commit they came from. A part whose input
is missing is reported as such, never filled in. See ``docs/evaluation.md``.
"""

from __future__ import annotations

import base64
import csv
import html
import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from lfnet.report import figures as rf
from lfnet.report.tables import residual_blocks, verdict_blocks

__all__ = ["build_report", "render_html", "render_markdown"]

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


def _mark(path: Path, read: list) -> Path:
    """``path``, noted in ``read`` (the inputs a report lists at its end)."""
    read.append(Path(path))
    return Path(path)


def _load_json(path: Path, read: list):
    return json.loads(_mark(path, read).read_text()) if Path(path).is_file() else None


def _load_examples(path: Path, read: list) -> dict | None:
    if not path.is_file():
        return None
    with np.load(_mark(path, read)) as z:
        ex = {k: z[k] for k in z.files}
    ex["meta"] = json.loads(str(ex["meta"]))
    return ex


def _summary_cell(s: Mapping | None, fmt: str) -> str:
    return "n/a" if s is None else f"{_f(s['mean'], fmt)} ± {_f(s['std'], fmt)} (n={s['n']})"


def _find_sweep(eval_dir: Path, sweep_dir) -> Path | None:
    cands = [Path(str(sweep_dir)).expanduser()] if sweep_dir else [eval_dir / "sweep", eval_dir]
    return next((c / "sweep.json" for c in cands if (c / "sweep.json").is_file()), None)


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

    Returns:
        ``{"markdown": path, "html": path, "figures": [paths], "sections": [titles]}``.

    Raises:
        FileNotFoundError: when ``eval_dir`` holds no ``metrics.json`` / ``run.json``.
    """
    eval_dir, out = Path(str(eval_dir)).expanduser(), Path(str(out)).expanduser()
    read: list[Path] = []
    metrics, run = _load_json(eval_dir / "metrics.json", read), _load_json(eval_dir / "run.json", read)
    if metrics is None or run is None:
        raise FileNotFoundError(f"{eval_dir} is not an lfnet-eval folder: metrics.json or run.json is missing")
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    blocks: list[tuple] = [("h1", title)]
    grid = run["data"]["grid"]
    methods = [m["name"] for m in run["methods"]]
    kinds = {m["name"]: m for m in run["methods"]}

    # ------------------------------------------------------------------ provenance
    env = run
    blocks += [
        ("h2", "Provenance"),
        (
            "table",
            ["item", "value"],
            [
                ["evaluation run", f"{env['created']} on {env['host']} ({env['platform']})"],
                [
                    "device",
                    f"{env['device']} — CPU {env.get('cpu')}, {env.get('cpu_count')} cores, torch threads "
                    f"{env.get('threads')}, numba threads {env.get('numba_threads')}, load {env.get('load_average')}",
                ],
                ["software", f"torch {env.get('torch')}, Python {env.get('python')}"],
                ["commit", f"{env.get('commit') or 'unknown'}{' (uncommitted changes)' if env.get('dirty') else ''}"],
                [
                    "data set",
                    f"{run['data']['root']} (family {run['data']['family']}, preset {run['data']['preset']}, "
                    f"config hash {str(run['data']['config_hash'])[:12]})",
                ],
                ["methods", ", ".join(methods)],
                ["evaluated", ", ".join(f"{s}: {len(i)}" for s, i in run["evaluated"].items())],
                ["LPIPS", "available" if run["lpips"]["available"] else f"unavailable: {run['lpips']['reason']}"],
            ],
        ),
        ("details", "the data set's generating config", json.dumps(run["data"]["config"], indent=1)),
    ]

    # ------------------------------------------------------------------ data set
    blocks += [("h2", "Data set"), ("pre", run["data"]["summary"])]
    if (eval_dir / "preview.png").is_file():
        (figs / "preview.png").write_bytes(_mark(eval_dir / "preview.png", read).read_bytes())
        blocks.append(
            ("img", "figures/preview.png", "Reference views of samples of each split (cf. the paper's Fig. 2)")
        )
    else:
        blocks.append(("p", "No preview.png in the evaluation folder."))

    # ------------------------------------------------------------------ methods × splits
    splits = list(metrics)
    rows = []
    has_lpips = any(metrics[s][m].get("lpips") is not None for s in metrics for m in metrics[s])
    for m in methods:
        for key, fmt in (("psnr", ".2f"), ("ssim", ".4f"), ("lpips", ".4f"))[: 3 if has_lpips else 2]:
            rows.append([m, key.upper(), *[_summary_cell(metrics[s][m].get(key), fmt) for s in splits]])
    blocks += [
        ("h2", "Methods × splits"),
        (
            "p",
            "Mean ± standard deviation over light fields of the mean over "
            "views, the reference view excluded; n = light fields.",
        ),
        ("table", ["method", "metric", *splits], rows),
    ]
    reasons = {e.get("lpips_unavailable") for s in splits for e in metrics[s].values() if e.get("lpips_unavailable")}
    blocks += [("p", f"LPIPS n/a: {r}") for r in sorted(reasons)]
    per_lf = _read_csv(eval_dir / "per_lightfield.csv", read)
    rank_by = run.get("examples_ranked_by", methods[0])
    worst = []
    for s in splits:
        mine = sorted((r for r in per_lf if r["split"] == s and r["method"] == rank_by), key=lambda r: float(r["psnr"]))
        worst += [
            [s, r["index"], r["volume_id"], r["tf_id"], _f(float(r["psnr"])), _f(float(r["ssim"]), ".4f")]
            for r in mine[:3]
        ]
    diff_to = {}
    for m in methods:
        k = kinds[m]
        base = (
            next(
                (
                    b["name"]
                    for b in run["methods"]
                    if b["kind"] == "warp"
                    and b["heuristic"] == k["heuristic"]
                    and b["refine_steps"] == k["refine_steps"]
                ),
                None,
            )
            if k["kind"] != "warp"
            else None
        )
        if base:
            diff_to[m] = base
    blocks += [
        ("h3", f"Lowest-scoring light fields ({rank_by}; all rows in per_lightfield.csv)"),
        ("table", ["split", "index", "volume", "TF", "PSNR", "SSIM"], worst),
    ]
    blocks += verdict_blocks(splits, metrics, per_lf, diff_to)

    # ------------------------------------------------------------------ per-view heat maps
    blocks.append(("h2", "Per-view quality"))
    for s in splits:
        p = rf.view_heatmaps(metrics[s], grid, figs / f"heatmap_{s}.png", title=f"{s}: mean SSIM and PSNR per view")
        blocks.append(("img", f"figures/{p.name}", f"{s}: SSIM and PSNR per angular position (reference framed)"))
        if diff_to:
            title = f"{s}: the change the network makes over its warp"
            p = rf.view_heatmaps(metrics[s], grid, figs / f"heatmap_change_{s}.png", title=title, diff_to=diff_to)
            blocks.append(
                ("img", f"figures/{p.name}", f"{s}: SSIM and PSNR of network − its warp per view (cf. Fig. 3)")
            )
    if not diff_to:
        blocks.append(("p", "No network method with a matching warp-only method: no SSIM-change map (Fig. 3)."))

    # ------------------------------------------------------------------ examples and residuals
    blocks.append(("h2", "Examples"))
    nets = [m for m in methods if kinds[m]["kind"] != "warp"]
    loaded = {}
    for s in splits:
        ex = _load_examples(eval_dir / "examples" / f"{s}.npz", read)
        if ex is None:
            blocks.append(("p", f"{s}: no examples file."))
            continue
        loaded[s] = ex
        warps = [m for m in methods if kinds[m]["kind"] == "warp"][:1]
        show = list(example_methods or dict.fromkeys([ex["meta"]["rank_by"], *warps]))
        p = rf.examples_figure(ex, figs / f"examples_{s}.png", show, 0, gain)
        caption = (f"{s}: {' / '.join(ex['meta']['labels'])} light fields (ranked by {ex['meta']['rank_by']}'s "
                   f"PSNR), view {ex['meta']['views'][0]} (cf. Figs. 5–6)")  # fmt: skip
        blocks.append(("img", f"figures/{p.name}", caption))
    blocks.append(("h2", "CNN residual"))
    for m in nets if loaded else []:
        p = rf.residual_figure(loaded, figs / f"residual_{_slug(m)}.png", m, -1, gain)
        blocks.append(("img", f"figures/{p.name}", f"the residual {m} adds, one light field per split (cf. Fig. 4d)"))
    if not nets:
        blocks.append(("p", "No network method was evaluated: there is no residual to show."))
    blocks += residual_blocks(_load_json(eval_dir / "residuals.json", read))

    # ------------------------------------------------------------------ timing
    blocks.append(("h2", "Timing"))
    timings = _load_json(eval_dir / "timings.json", read)
    if not timings or "unavailable" in timings:
        blocks.append(("p", f"Timing unavailable: {(timings or {}).get('unavailable', 'no timings.json')}"))
    else:
        cols = ["render_reference", "depth_heuristic", "disparity", "warp", "cnn", "total", "full_render"]
        trows = [
            [m, *[_f(t[c], ".1f") for c in cols], _f(t["speedup"], ".1f") + "×"] for m, t in timings["methods"].items()
        ]
        sizes = sorted({tuple(x["size"]) for x in timings["samples"]})
        blocks += [
            (
                "p",
                f"Median ms over {timings['repeats']} calls per stage (the paper's Table 1), mean over "
                f"{len(timings['samples'])} re-rendered sample(s) of {timings['samples'][0]['split']} at "
                f"{', '.join(f'{w}×{h}' for h, w in sizes)} px, {timings['grid'][0]}×{timings['grid'][1]} views, "
                f"device {timings['device']}, render backend {timings['backend']}; full_render ray-casts every "
                "view with the same settings in the same run; speed-up = full_render / total.",
            ),
            ("table", ["method", *cols, "speed-up"], trows),
        ]
        p = rf.timing_figure(timings, figs / "timings.png")
        blocks.append(("img", f"figures/{p.name}", "stage times per method and the full ray-cast light field"))
    bench_path = Path(str(bench)).expanduser() if bench else None
    if bench_path is not None and bench_path.is_dir():
        bench_path = bench_path / "bench.json"
    b = _load_json(bench_path, read) if bench_path else None
    if bench_path and b is None:
        blocks.append(("p", f"bench.json not found at {bench_path}."))
    elif b:
        st = b.get("stages_ms", {})
        blocks += [
            ("h3", f"lfnet-bench ({bench_path})"),
            (
                "table",
                ["quantity", "value"],
                [
                    *[[f"{k} (ms)", _f(v, ".1f")] for k, v in st.items()],
                    ["speed-up without CNN", _f(b.get("speedup_no_cnn"), ".1f")],
                    ["device", str(b.get("device"))],
                    ["config", json.dumps(b.get("config"))],
                    ["speed-up vs VTK", _f(b.get("speedup_vs_vtk"), ".1f")],
                ],
            ),
        ]

    # ------------------------------------------------------------------ sweep
    blocks.append(("h2", "Speed/accuracy trade"))
    sweep_json = _find_sweep(eval_dir, sweep_dir)
    if sweep_json is None:
        blocks.append(
            (
                "p",
                "The sweep was not run (no sweep.json found): run `lfnet-eval sweep=true` or "
                "`python scripts/sweep.py`.",
            )
        )
    else:
        from lfnet.evaluation.sweep import sweep_table
        from lfnet.evaluation.sweep_figure import speed_accuracy_plot

        sw = json.loads(_mark(sweep_json, read).read_text())
        p = speed_accuracy_plot(sw, figs / "speed_accuracy.png")
        rec, e = sw["recommendation"], sw["environment"]
        scenes = ", ".join(
            f"{s['name']} ({s['volume']} {'×'.join(map(str, s['shape']))}, TF {s['tf']})" for s in sw["scenes"]
        )
        blocks += [
            (
                "p",
                f"From {sweep_json} ({e['created']}, {e['host']}, device {e['device']}, "
                f"load average {e.get('load_average')}, commit "
                f"{e.get('commit') or 'unknown'}{' (uncommitted changes)' if e.get('dirty') else ''}; took "
                f"{sw['wall_s']:.0f} s). Scenes: {scenes}. Exact light field: {json.dumps(sw['exact'])}. "
                f"Time: median of at least {sw['repeats']} calls after a warm-up (more for fast points, until "
                f"{sw.get('min_time_s', 0):g} s; {sw['cnn_repeats']} for CNN points, {sw.get('raycast_repeats', 1)} "
                "for ray-casting).",
            ),
            ("img", f"figures/{p.name}", "time (log) vs PSNR; dashed: Pareto front; star: recommended"),
            ("raw_md", sweep_table(sw)),
            (
                "p",
                f"Recommended default — rule: {rec['rule']}: **{rec.get('label', 'none')}**"
                + (
                    f" ({_f(rec.get('time_ms'), '.1f')} ms, {_f(rec.get('psnr'))} dB; best synthesis PSNR "
                    f"{_f(rec.get('best_psnr'))} dB)."
                    if rec.get("index") is not None
                    else f": {rec.get('reason')}."
                )
                + (
                    f" Ray-casting points faster *and* better: {', '.join(rec['raycast_points_faster_and_better'])}."
                    if rec.get("raycast_points_faster_and_better")
                    else ""
                ),
            ),
            (
                "p",
                "CNN points without a checkpoint are untrained networks: their time is real, their PSNR "
                "is meaningless and reported as n/a.",
            ),
        ]
    read = list(dict.fromkeys(read))
    blocks += [("h2", "Files read"), ("pre", "\n".join(f"{p} ({p.stat().st_size} bytes)" for p in read))]
    md, page = render_markdown(blocks), render_html(blocks, out, title)
    (out / "report.md").write_text(md)
    (out / "report.html").write_text(page)
    return {
        "markdown": out / "report.md",
        "html": out / "report.html",
        "figures": sorted(figs.glob("*.png")),
        "sections": [b[1] for b in blocks if b[0] == "h2"],
    }


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _read_csv(path: Path, read: list) -> list[dict]:
    if not path.is_file():
        return []
    with open(_mark(path, read), newline="") as f:
        return list(csv.DictReader(f))


def _md_table(header, rows) -> str:
    esc = [str(h).replace("|", "\\|") for h in header]
    out = ["| " + " | ".join(esc) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(out)


def render_markdown(blocks) -> str:
    """Markdown of the report's blocks (images referenced by relative path)."""
    parts = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            parts.append("#" * int(kind[1]) + " " + b[1])
        elif kind == "p":
            parts.append(b[1])
        elif kind in ("pre", "details"):
            parts.append(
                (f"<details><summary>{b[1]}</summary>\n\n" if kind == "details" else "")
                + "```\n"
                + b[-1]
                + "\n```"
                + ("\n</details>" if kind == "details" else "")
            )
        elif kind == "table":
            parts.append(_md_table(b[1], b[2]))
        elif kind == "img":
            parts.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*")
        elif kind == "raw_md":
            parts.append(b[1])
    return "\n\n".join(parts) + "\n"


def _inline_md(text: str) -> str:
    import re

    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    t = re.sub(r"`(.+?)`", r"<code>\1</code>", t)
    return re.sub(r"\*(.+?)\*", r"<i>\1</i>", t)


def render_html(blocks, root: Path, title: str) -> str:
    """A self-contained HTML page of the report's blocks: images inlined as base64 PNGs."""
    body = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{html.escape(b[1])}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_md(b[1])}</p>")
        elif kind == "pre":
            body.append(f"<pre>{html.escape(b[1])}</pre>")
        elif kind == "details":
            body.append(f"<details><summary>{html.escape(b[1])}</summary><pre>{html.escape(b[2])}</pre></details>")
        elif kind == "table":
            head = "".join(f"<th>{html.escape(str(h))}</th>" for h in b[1])
            rows = "".join("<tr>" + "".join(f"<td>{_inline_md(str(c))}</td>" for c in r) + "</tr>" for r in b[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "img":
            data = base64.b64encode((root / b[1]).read_bytes()).decode()
            body.append(
                f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(b[2])}">'
                f"<figcaption>{html.escape(b[2])}</figcaption></figure>"
            )
        elif kind == "raw_md":
            lines = [ln for ln in b[1].splitlines() if ln.strip() and not set(ln) <= set("|-:")]
            cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
            head = "".join(f"<th>{html.escape(c)}</th>" for c in cells[0])
            rows = "".join("<tr>" + "".join(f"<td>{_inline_md(c)}</td>" for c in r) + "</tr>" for r in cells[1:])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
    style = (
        "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:0.85em;margin:0.5em 0}td,th{border:1px solid #ccc;"
        "padding:2px 6px;text-align:right}th{background:#f0f0f0}td:first-child{text-align:left}"
        "img{max-width:100%}figure{margin:1em 0}figcaption{font-size:0.85em;color:#555}"
        "pre{background:#f6f6f6;padding:0.5em;overflow-x:auto;font-size:0.8em}"
    )
    return (
        f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
