"""Writing images: PNGs of views, grids and quilts, colour-mapped disparity, and animated view sweeps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image

__all__ = ["colour_map", "save_gif", "save_png", "serpentine_order", "to_uint8"]


def to_uint8(img: torch.Tensor | np.ndarray) -> np.ndarray:
    """``[3, H, W]`` (or ``[H, W]``) floats in [0, 1] → ``[H, W, 3]`` (or ``[H, W]``) uint8, rounded."""
    a = img.detach().cpu().float().numpy() if isinstance(img, torch.Tensor) else np.asarray(img, np.float32)
    if a.ndim == 3:
        a = np.moveaxis(a, 0, -1)
    return np.clip(np.rint(a * 255.0), 0, 255).astype(np.uint8)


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
