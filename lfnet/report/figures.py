"""Figures of the evaluation report, each drawn only from files an ``lfnet-eval`` run wrote (the sweep's own
figure is :func:`lfnet.evaluation.sweep_figure.speed_accuracy_plot`).

- :func:`view_heatmaps`: a metric per angular position for every method (the paper's Fig. 3), and the change a
  network makes over its warp;
- :func:`examples_figure`: low / middling / high light fields of a split with difference images (Figs. 5–6);
- :func:`residual_figure`: the residual a network adds (Fig. 4d);
- :func:`timing_figure`: the stage times of each method next to ray-casting every view (Table 1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from lfnet.images import pyplot as _plt
from lfnet.images import save_figure as _save

__all__ = ["examples_figure", "residual_figure", "timing_figure", "view_heatmaps"]


def _grid_image(values: Sequence, grid: Sequence[int]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=np.float64).reshape(int(grid[0]), int(grid[1]))


def view_heatmaps(
    split_metrics: Mapping,
    grid: Sequence[int],
    path: Path,
    metrics: Sequence[str] = ("ssim", "psnr"),
    title: str = "",
    diff_to: Mapping[str, str] | None = None,
) -> Path:
    """Rows of metrics, one panel per method: the mean metric at each angular position (grid rows × cols; the
    reference view framed), one colour scale per row.

    Args:
        split_metrics: ``metrics.json[split]``.
        diff_to: method → baseline method; then each panel shows method − baseline, with the values written in
            (the paper's Fig. 3).
    """
    plt = _plt()
    names = list(diff_to) if diff_to else list(split_metrics)
    rows, cols = int(grid[0]), int(grid[1])
    fig, axs = plt.subplots(
        len(metrics), len(names), figsize=(2.6 * len(names) + 1.0, 2.7 * len(metrics)), squeeze=False,
        layout="constrained",
    )  # fmt: skip
    for i, metric in enumerate(metrics):
        imgs = {}
        for n in names:
            img = _grid_image(split_metrics[n]["per_view"][metric], grid)
            if diff_to:
                img = img - _grid_image(split_metrics[diff_to[n]]["per_view"][metric], grid)
            imgs[n] = img
        finite = np.concatenate([v[np.isfinite(v)] for v in imgs.values()])
        finite = finite if finite.size else np.zeros(1)
        if diff_to:
            m = float(np.max(np.abs(finite))) or 1e-12
            lo, hi, cmap = -m, m, "RdBu"
        else:
            lo, hi, cmap = float(finite.min()), float(finite.max()), "viridis"
        for ax, n in zip(axs[i], names):
            img = imgs[n]
            im = ax.imshow(img, cmap=cmap, vmin=lo, vmax=hi)
            ref = split_metrics[n].get("reference_view")
            if ref is not None:
                r, c = divmod(int(ref), cols)
                ax.add_patch(plt.Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, ec="red", lw=1.5))
            if diff_to and rows * cols <= 100:
                fmt = "{:+.2f}" if metric == "psnr" else "{:+.3f}"
                for (r, c), v in np.ndenumerate(img):
                    text = "" if not np.isfinite(v) else fmt.format(v)
                    ax.text(c, r, text, ha="center", va="center", fontsize=4.5)
            ax.set_title(n if not diff_to else f"{n}\n− {diff_to[n]}", fontsize=7)
            ax.set_xticks(range(cols))
            ax.set_yticks(range(rows))
            ax.tick_params(labelsize=5)
        label = metric.upper() + (" change" if diff_to else "")
        fig.colorbar(im, ax=axs[i].tolist(), shrink=0.8, label=label)
    if title:
        fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def _hwc(a: np.ndarray) -> np.ndarray:
    return np.moveaxis(np.asarray(a), 0, -1)


def examples_figure(ex: Mapping, path: Path, methods: Sequence[str], view_slot: int = 0, gain: float = 4.0) -> Path:
    """Rows low / middling / high; columns ground truth, then per method the synthesis and ``gain``×|difference|.

    Args:
        ex: an ``examples/{split}.npz`` loaded into a dict, with ``meta`` decoded.
        methods: which of its methods to show.
        view_slot: which of the stored views (index into ``meta["views"]``).
    """
    plt = _plt()
    meta = ex["meta"]
    K = len(meta["labels"])
    ncol = 1 + 2 * len(methods)
    fig, axs = plt.subplots(K, ncol, figsize=(1.9 * ncol, 2.1 * K), squeeze=False, layout="constrained")
    for k, label in enumerate(meta["labels"]):
        gt = ex["target"][k, view_slot].astype(np.float64) / 255
        axs[k, 0].imshow(_hwc(gt), interpolation="nearest")
        vid, tid = meta["ids"][k]
        axs[k, 0].set_title(f"{label}: #{meta['indices'][k]}\n{vid} {tid}\nground truth", fontsize=6)
        for j, name in enumerate(methods):
            m = meta["methods"].index(name)
            pred = ex[f"pred_{m}"][k, view_slot].astype(np.float64) / 255
            s = meta["scores"][label][name]
            axs[k, 1 + 2 * j].imshow(_hwc(pred), interpolation="nearest")
            axs[k, 1 + 2 * j].set_title(f"{name}\nLF {s['psnr']:.2f} dB, SSIM {s['ssim']:.3f}", fontsize=6)
            axs[k, 2 + 2 * j].imshow(np.clip(gain * np.abs(_hwc(pred - gt)), 0, 1), interpolation="nearest")
            axs[k, 2 + 2 * j].set_title(f"{gain:g}×|difference|", fontsize=6)
    for ax in axs.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        f"{meta['split']}: view {meta['views'][view_slot]}, light fields ranked by {meta['rank_by']}", fontsize=8
    )
    return _save(fig, path)


def residual_figure(examples: Mapping[str, Mapping], path: Path, method: str, view_slot: int = -1,
                    gain: float = 4.0) -> Path:  # fmt: skip
    """One row per split (its middling example, else its first): the warp, the network's output, the residual it
    added (output − warp, signed, ×``gain``, grey = 0) and the ground truth.

    Args:
        examples: split → an ``examples/{split}.npz`` loaded into a dict (``meta`` decoded).
    """
    plt = _plt()
    fig, axs = plt.subplots(len(examples), 4, figsize=(7.6, 2.1 * len(examples)), squeeze=False, layout="constrained")
    for row, (split, ex) in enumerate(examples.items()):
        meta = ex["meta"]
        m = meta["methods"].index(method)
        k = meta["labels"].index("middling") if "middling" in meta["labels"] else 0
        pred = ex[f"pred_{m}"][k, view_slot].astype(np.float64) / 255
        warped = ex[f"warped_{m}"][k, view_slot].astype(np.float64) / 255
        res = ex[f"residual_{m}"][k, view_slot].astype(np.float64)
        gt = ex["target"][k, view_slot].astype(np.float64) / 255
        panels = [
            (warped, f"{split} #{meta['indices'][k]} ({meta['labels'][k]}): warped"),
            (pred, f"{method}"),
            (np.clip(0.5 + gain * res, 0, 1), f"residual ×{gain:g} (max |r| {np.abs(res).max():.3f})"),
            (gt, "ground truth"),
        ]
        for ax, (img, title) in zip(axs[row], panels):
            ax.imshow(_hwc(img), interpolation="nearest")
            ax.set_title(title, fontsize=6)
            ax.set_xticks([])
            ax.set_yticks([])
        view = meta["views"][view_slot]
    fig.suptitle(f"the residual {method} adds, view {view}", fontsize=8)
    return _save(fig, path)


def timing_figure(timings: Mapping, path: Path) -> Path:
    """Stacked stage times per method and the full ray-cast light field, log axis."""
    from lfnet.synthesis.timing import TIMING_KEYS

    plt = _plt()
    methods = list(timings["methods"])
    fig, ax = plt.subplots(figsize=(8, 0.45 * (len(methods) + 1) + 1.2), layout="constrained")
    y = np.arange(len(methods) + 1)
    left = np.zeros(len(methods))
    for i, key in enumerate(TIMING_KEYS):
        vals = np.array([timings["methods"][m][key] for m in methods])
        ax.barh(y[:-1], vals, left=left, color=plt.cm.tab10(i), label=key)
        left += vals
    full = next(iter(timings["methods"].values()))["full_render"]
    ax.barh([y[-1]], [full], color="grey", label="ray-cast every view")
    ax.set_yticks(y, [*methods, "full render"], fontsize=7)
    ax.set_xlabel("ms (linear)")
    ax.legend(fontsize=7, loc="lower right")
    ax.invert_yaxis()
    return _save(fig, path)
