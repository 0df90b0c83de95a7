"""Writing images: PNGs of views, grids and quilts, colour-mapped disparity, animated view sweeps, and the
matplotlib figures of the sweep and the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image

__all__ = ["colour_map", "pyplot", "quantise", "save_figure", "save_gif", "save_png", "serpentine_order", "to_uint8"]


def quantise(x: torch.Tensor | np.ndarray) -> np.ndarray:
    """Floats in [0, 1] → uint8 ``round(255·x)`` (clamped), any shape, layout unchanged: the one conversion
    used for data-set shards, evaluation examples and every PNG.

    >>> quantise(np.array([0.0, 0.5, 1.2], np.float32)).tolist()
    [0, 128, 255]
    """
    a = x.detach().cpu().float().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, np.float32)
    return np.clip(np.rint(a * np.float32(255.0)), 0, 255).astype(np.uint8)


def to_uint8(img: torch.Tensor | np.ndarray) -> np.ndarray:
    """``[3, H, W]`` (or ``[H, W]``) floats in [0, 1] → ``[H, W, 3]`` (or ``[H, W]``) uint8 (:func:`quantise`)."""
    a = quantise(img)
    return np.moveaxis(a, 0, -1) if a.ndim == 3 else a


def save_png(img, path: str | Path) -> Path:
    path = Path(path)
    Image.fromarray(to_uint8(img)).save(path, optimize=True)
    return path


def colour_map(values: torch.Tensor, cmap: str = "viridis", lo=None, hi=None) -> np.ndarray:
    """A ``[H, W]`` map → ``[3, H, W]`` float colours (matplotlib colour map, range ``lo..hi``)."""
    import matplotlib

    v = values.detach().cpu().double().numpy().squeeze()
    lo = float(np.nanmin(v)) if lo is None else lo
    hi = float(np.nanmax(v)) if hi is None else hi
    t = (v - lo) / (hi - lo) if hi > lo else np.zeros_like(v)
    rgb = matplotlib.colormaps[cmap](np.clip(t, 0, 1))[..., :3]
    return np.moveaxis(rgb, -1, 0).astype(np.float32)


def serpentine_order(rows: int, cols: int) -> list[int]:
    """View indices row by row, alternating direction, so consecutive views are neighbours."""
    order = []
    for r in range(rows):
        cs = range(cols) if r % 2 == 0 else range(cols - 1, -1, -1)
        order.extend(r * cols + c for c in cs)
    return order


def save_gif(lf: torch.Tensor, grid: tuple[int, int], path: str | Path, ms_per_frame: int = 80) -> Path:
    """An animated GIF sweeping through the views of ``lf [V, 3, H, W]`` in serpentine order (and back)."""
    order = serpentine_order(*grid)
    order = order + order[-2:0:-1]
    frames = [Image.fromarray(to_uint8(lf[i])) for i in order]
    path = Path(path)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=ms_per_frame, loop=0, optimize=True)
    return path


def pyplot():
    """``matplotlib.pyplot`` on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path) -> Path:
    """Save a matplotlib figure as a PNG (white background, 100 dpi), creating folders, and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, facecolor="white")
    pyplot().close(fig)
    return path
