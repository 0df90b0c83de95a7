"""Write ``docs/phantoms.png``: mid-slices and a MIP of three head and three heart phantoms.

Each row is one subject at its default shape: axial, coronal and sagittal slices through the volume centre,
then for the head an axial slice higher up (cortical folding) and for the heart a coronal maximum-intensity
projection of the anterior half (aorta, pulmonary trees and the coronary arteries along the heart). Display
follows the radiological convention: the subject's left (world ``+x``) on the image right, anterior (``+z``)
at the top of axial slices and on the left of sagittal ones, superior (``+y``) up.

The figure behind ``scripts/phantom_slices.py`` (its thin entry point)::

    python scripts/phantom_slices.py [--out docs/phantoms.png] [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

import numpy as np
from PIL import Image

from data_gen.phantoms import PHANTOMS

__all__ = ["main", "views"]

#: the figure's default home: ``docs/phantoms.png`` of the repository
DEFAULT_OUT = Path(__file__).resolve().parents[2] / "docs" / "phantoms.png"


def views(data: np.ndarray, kind: str) -> list[tuple[str, np.ndarray]]:
    """Display images ``(rows, cols)`` of a ``D×H×W`` volume: axial, coronal, sagittal mid-slices, and for
    the heart an anterior-half coronal MIP, for the head an axial slice higher up (through the cortex)."""
    d, h, w = (n // 2 for n in data.shape)
    out = [
        ("axial (A up)", data[::-1, h, :]),  # rows: z from anterior; cols: x (subject's left on the right)
        ("coronal", data[d, ::-1, :]),  # rows: y from the top
        ("sagittal (A left)", data[::-1, ::-1, w].T),  # rows: y from the top; cols: z from anterior
    ]
    if kind == "heart":  # the anterior half: coronaries show along the heart's outline
        out.append(("anterior-half MIP", data[d:].max(axis=0)[::-1, :]))
    else:
        out.append(("axial at 70 % height", data[::-1, int(0.7 * data.shape[1]), :]))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [(kind, seed) for kind in ("head", "heart") for seed in args.seeds]
    fig, axes = plt.subplots(len(rows), 4, figsize=(8.4, 2.25 * len(rows)), squeeze=False)
    for r, (kind, seed) in enumerate(rows):
        t0 = time.perf_counter()
        vol = PHANTOMS[kind](seed)
        print(f"{vol.name} {vol.shape} spacing={vol.spacing}: {time.perf_counter() - t0:.2f} s")
        data = vol.numpy()
        for c, (title, img) in enumerate(views(data, kind)):
            ax = axes[r, c]
            # physical aspect: rows/cols follow the spacing of the axes they show
            sz, sy, sx = vol.spacing
            aspect = {0: sz / sx, 1: sy / sx, 2: sy / sz, 3: sy / sx if kind == "heart" else sz / sx}[c]
            ax.imshow(img, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest", aspect=aspect)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{vol.name}: {title}" if c == 0 else title, fontsize=7)
    fig.tight_layout(pad=0.3)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110)
    plt.close(fig)
    buf.seek(0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.open(buf).convert("L").save(args.out, optimize=True)  # greyscale keeps the file small
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KiB)")
