"""Summaries of a data set on disk (``lfnet-generate info=true``, ``lfnet-eval``'s ``run.json``): a printed
summary and a preview PNG of reference views (a few samples per split, like the paper's Fig. 2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lfnet.dataset.reader import MANIFEST, open_dataset, read_manifest, split_names
from lfnet.lightfield import reference_view

__all__ = ["dataset_roots", "info", "preview", "summary"]


def dataset_roots(root: Path) -> list[Path]:
    """``root`` itself when it is a data set, else its sub-folders that are (one per family).

    Raises:
        FileNotFoundError: when there is none.
    """
    root = Path(root)
    if (root / MANIFEST).is_file() or list(root.glob("manifest.part-*.json")):
        return [root]
    subs = sorted(p.parent for p in root.glob(f"*/{MANIFEST}"))
    if not subs:
        raise FileNotFoundError(f"no data set at {root}: neither {MANIFEST} nor */{MANIFEST} found")
    return subs


def _mb(n: float) -> str:
    return f"{n / 2**20:.1f} MiB"


def summary(root: Path) -> str:
    """A few lines describing a data set: sizes, splits, pools and how fast it was made."""
    m = read_manifest(root)
    H, W = m["image_size"]
    lines = [
        f"data set {root}  (family {m.get('family')}, preset {m.get('preset')}, format {m['format_version']})",
        f"  {m['grid'][0]}×{m['grid'][1]} views of {W}×{H} px, reference view {tuple(m['reference_index'])}, "
        f"depth heuristics: {', '.join(m['heuristics'])}",
    ]
    for split in split_names(m):
        s = m["splits"][split]
        nbytes = sum(e["bytes"] for e in m["shards"].values() if e["split"] == split)
        subj, tfs = m["pools"]["subjects"][split], m["pools"]["tfs"][split]
        lines.append(
            f"  {split:<14} {s['n_samples']:>6} light fields in {s['n_shards']:>4} shards ({_mb(nbytes)}); "
            f"{len(subj)} subjects [{', '.join(subj[:3])}{', …' if len(subj) > 3 else ''}], "
            f"{len(tfs)} TFs [{', '.join(tfs[:3])}{', …' if len(tfs) > 3 else ''}]"
        )
    st = m.get("stats") or {}
    if st.get("samples"):
        n = st["samples"]
        lines.append(
            f"  generated {n} LF: render {1e3 * st['render_s'] / n:.0f} ms, write {1e3 * st['write_s'] / n:.0f} "
            f"ms, volumes {1e3 * st['volume_s'] / n:.0f} ms per LF; "
            f"{60 * n / max(st['wall_s'], 1e-9):.1f} LF/min"
        )
    return "\n".join(lines)


def preview(root: Path, path: Path, samples: int = 4) -> Path:
    """Save the reference views of ``samples`` evenly spaced samples per split (rows) to ``path``.

    Every shard read is verified first (checksum, config, pools), as for any read.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    splits = open_dataset(root)
    n_cols = max(1, int(samples))
    fig, axes = plt.subplots(
        len(splits), n_cols, figsize=(2.2 * n_cols, 2.5 * len(splits)), squeeze=False, facecolor="white"
    )
    for r, (split, ds) in enumerate(splits.items()):
        picks = np.unique(np.linspace(0, len(ds) - 1, min(n_cols, len(ds))).round().astype(int))
        ref = reference_view(ds.grid)
        for c in range(n_cols):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c >= len(picks):
                ax.axis("off")
                continue
            item = ds.get(int(picks[c]), views=[ref], heuristics=())
            ax.imshow(item["lightfield"][0].permute(1, 2, 0).numpy(), interpolation="nearest")
            ax.set_title(f"#{int(picks[c])} {item['volume_id']}\n{item['tf_id']}", fontsize=7)
            if c == 0:
                ax.set_ylabel(split, fontsize=9)
        ds.close()
    fig.suptitle(f"{Path(root).name}: reference views", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def info(root: Path, out: Path, samples: int = 4) -> list[Path]:
    """Print the summary of each data set under ``root`` and write ``{out}/preview_{name}.png``.

    Returns:
        The preview files.
    """
    written = []
    for r in dataset_roots(Path(root)):
        print(summary(r))
        png = preview(r, Path(out) / f"preview_{r.name}.png", samples)
        print(f"  preview: {png}")
        written.append(png)
    return written
