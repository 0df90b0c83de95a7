"""Writing images: PNGs of views, grids and quilts, colour-mapped disparity, animated view sweeps, and the
matplotlib figures of the sweep and the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image

__all__ = ["PNG_LEVEL", "colour_map", "pyplot", "quantise", "save_figure", "save_gif", "save_png", "serpentine_order",
           "to_uint8"]  # fmt: skip

#: zlib level of the PNGs lfnet writes: level 1 encodes a 2062² views grid in ~0.18 s, 13 times faster than
#: ``optimize=True`` (level 9 and a filter search, 2.4 s) for files ~25 % larger; the pixels are the same
PNG_LEVEL = 1


def quantise(x: torch.Tensor | np.ndarray) -> np.ndarray:
    """Floats in [0, 1] → uint8 ``round(255·x)`` (clamped), any shape, layout unchanged: the one conversion
    used for data-set shards, evaluation examples and every PNG. uint8 input is taken as quantised already and
    comes back unchanged (as a numpy array), so the files of one light field can share one conversion.

    >>> quantise(np.array([0.0, 0.5, 1.2], np.float32)).tolist()
    [0, 128, 255]
    """
    if isinstance(x, torch.Tensor) and x.dtype == torch.uint8:
        return x.detach().cpu().numpy()
    if isinstance(x, np.ndarray) and x.dtype == np.uint8:
        return x
    a = x.detach().cpu().float().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, np.float32)
    t = np.array(a, np.float32)  # one float32 temporary, scaled, rounded and clamped in place
    t *= np.float32(255.0)
    np.rint(t, out=t)
    np.clip(t, 0, 255, out=t)
    return t.astype(np.uint8)


def to_uint8(img: torch.Tensor | np.ndarray) -> np.ndarray:
    """``[3, H, W]`` (or ``[H, W]``) floats in [0, 1] → ``[H, W, 3]`` (or ``[H, W]``) uint8 (:func:`quantise`)."""
    a = quantise(img)
    return np.moveaxis(a, 0, -1) if a.ndim == 3 else a


def save_png(img, path: str | Path, compress_level: int = PNG_LEVEL) -> Path:
    """``img`` (:func:`to_uint8`'s input) as a PNG at zlib level ``compress_level`` (0–9)."""
    path = Path(path)
    Image.fromarray(to_uint8(img)).save(path, compress_level=compress_level)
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


def save_gif(lf: torch.Tensor, grid: tuple[int, int], path: str | Path, ms_per_frame: int = 80,
             palette_views: int = 16) -> Path:  # fmt: skip
    """An animated GIF sweeping through the views of ``lf [V, 3, H, W]`` (floats in [0, 1] or uint8 pixels) in
    serpentine order (and back).

    All frames share one 256-colour palette, Pillow's median cut of ``palette_views`` views spread over the grid,
    each frame mapped to it without dithering: no colour flicker from frame to frame, and 5 times faster than a
    median cut of every frame (the head's sweep: 0.13 s against 0.64 s, 48 dB against 55 dB to the views' pixels;
    the GIF is a preview: ``lightfield.npz`` and the PNGs keep the exact pixels)."""
    order = serpentine_order(*grid)
    order = order + order[-2:0:-1]
    pixels = np.moveaxis(quantise(lf), 1, -1)  # [V, H, W, 3], converted once (uint8 input passes through)
    sample = np.linspace(0, len(pixels) - 1, min(len(pixels), max(1, palette_views))).round().astype(int)
    palette = Image.fromarray(np.ascontiguousarray(np.concatenate(pixels[sample], axis=0))).quantize(
        256, method=Image.Quantize.MEDIANCUT
    )
    indexed = {i: Image.fromarray(np.ascontiguousarray(pixels[i])).quantize(palette=palette, dither=Image.Dither.NONE)
               for i in sorted(set(order))}  # fmt: skip
    frames = [indexed[i] for i in order]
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
