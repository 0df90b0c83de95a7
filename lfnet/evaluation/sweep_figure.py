"""The speed/accuracy figure of the sweep (``figures/speed_accuracy.png``), also shown in the report."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from lfnet.images import pyplot as _plt
from lfnet.images import save_figure as _save

__all__ = ["speed_accuracy_plot"]


def speed_accuracy_plot(result: Mapping, path: Path) -> Path:
    """Time (ms, log axis) against PSNR for every sweep point; the Pareto front as a line, the recommended
    default as a star, time-only points (untrained CNNs) as ticks along the bottom."""
    plt = _plt()
    pts = result["points"]
    fig, ax = plt.subplots(figsize=(10, 5.5), layout="constrained")
    axes = sorted({p["axis"] for p in pts})
    colours = {a: plt.cm.tab20(i % 20) for i, a in enumerate(axes)}
    colours["base"] = "black"
    scored = [p for p in pts if p.get("psnr") is not None]
    for a in axes:
        mine = [p for p in scored if p["axis"] == a]
        if mine:
            marker = {"raycast": "s", "size": "^", "plan": "P"}.get(a, "o")
            label = f"{a} (vs its own exact LF; not in the front)" if a in ("size", "baseline") else a
            ax.scatter(
                [p["time_ms"] for p in mine],
                [p["psnr"] for p in mine],
                color=colours[a],
                marker=marker,
                label="the planner's picks" if a == "plan" else label,
                zorder=6 if a == "plan" else 3,
                s=90 if a == "plan" else 28,
                edgecolors="k" if a == "plan" else None,
            )
    for p in scored:
        ax.annotate(p["label"], (p["time_ms"], p["psnr"]), fontsize=6.5, xytext=(3, 3), textcoords="offset points")
    # the re-cast knob as a curve from the warp alone (the base), and the oracle's curve above it
    base = next((p for p in scored if p["axis"] == "base"), None)
    for axis, ls in (("recast", "-"), ("oracle", ":")):
        curve = sorted((p for p in scored if p["axis"] == axis and p["recast"] != "auto"), key=lambda p: p["recast"])
        if curve and base is not None:
            curve = [base, *curve]
            ax.plot([p["time_ms"] for p in curve], [p["psnr"] for p in curve], ls=ls, lw=1.2, color=colours[axis],
                    zorder=2)  # fmt: skip
    front = [pts[i] for i in result.get("pareto_front", [])]
    if front:
        ax.step(
            [p["time_ms"] for p in front],
            [p["psnr"] for p in front],
            where="post",
            color="k",
            lw=1,
            ls="--",
            zorder=2,
            label="Pareto front",
        )
        ax.scatter(
            [p["time_ms"] for p in front], [p["psnr"] for p in front], facecolors="none", edgecolors="k", s=90, zorder=4
        )
    checked = [p for p in scored if p.get("check_psnr") is not None and p.get("check_low") is not None]
    if checked:  # each point's check: its estimate and 95 % interval, beside the measured PSNR
        ax.errorbar(
            [p["time_ms"] for p in checked],
            [p["check_psnr"] for p in checked],
            yerr=[
                [p["check_psnr"] - p["check_low"] for p in checked],
                [p["check_high"] - p["check_psnr"] for p in checked],
            ],
            fmt="_",
            color="0.45",
            lw=0.8,
            capsize=2,
            zorder=2,
            label="checked (95 %)",
        )
    rec = result.get("recommendation") or {}
    if rec.get("index") is not None:
        p = pts[rec["index"]]
        ax.scatter(
            [p["time_ms"]],
            [p["psnr"]],
            marker="*",
            s=260,
            color="gold",
            edgecolors="k",
            zorder=5,
            label=f"recommended: {p['label']}",
        )
    time_only = [p for p in pts if p.get("psnr") is None]
    if scored and time_only:
        lo = min(p["psnr"] for p in scored)
        for p in time_only:
            ax.axvline(p["time_ms"], color="grey", lw=0.8, ls=":")
            ax.annotate(
                f"{p['label']} (time only)",
                (p["time_ms"], lo),
                fontsize=6.5,
                rotation=90,
                xytext=(2, 0),
                textcoords="offset points",
                color="grey",
            )
    ax.set_xscale("log")
    ax.set_xlabel("wall time per light field (ms, log scale)")
    ax.set_ylabel("PSNR vs the exact ray-cast light field (dB)")
    rule = rec.get("rule", "")
    ax.set_title(f"speed/accuracy trade\nrecommended = {rule}", fontsize=8.5)
    ax.grid(True, which="both", alpha=0.3)
    from matplotlib.ticker import ScalarFormatter

    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)
