"""``tf.png``: the transfer function drawn over the volume's histogram.

Layout (``width × height`` pixels, one column per intensity ``t_j = j / (width − 1)`` in [0, 1]):

- the top panel (``height − strip − axis`` rows) shows the histogram of the volume's normalised intensities
  as grey bars (log counts, so air and padding do not flatten the rest) and the TF's opacity as a white
  curve (alpha 0 at the bottom row, 1 at the top row);
- the colour strip (``strip`` rows) below it shows the TF's colour at ``t_j`` (not premultiplied);
- the axis (``axis`` rows) labels the intensity in the volume's raw units (HU for a CT) through its
  :class:`~lfnet.io.intensity.IntensityMapping`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

__all__ = ["tf_preview"]

_BG = (24, 24, 24)
_BAR = (96, 96, 96)
_CURVE = (255, 255, 255)
_TEXT = (200, 200, 200)


def _histogram(source, bins: int) -> np.ndarray:
    from lfnet.volume import Volume

    if isinstance(source, Volume):  # (a compact volume counts its levels: no copy of the voxels)
        return source.histogram(bins).astype(np.float64)
    if isinstance(source, torch.Tensor):
        values = source.detach().cpu().numpy()
    else:
        values = np.asarray(source)
    if values.ndim == 1 and values.size == bins:
        return values.astype(np.float64)  # already a histogram over [0, 1]
    counts, _ = np.histogram(np.clip(values.reshape(-1), 0.0, 1.0), bins=bins, range=(0.0, 1.0))
    return counts.astype(np.float64)


def tf_preview(
    tf,
    volume_or_histogram,
    path,
    mapping=None,
    *,
    width: int = 512,
    height: int = 176,
    strip: int = 24,
    axis: int = 24,
    bins: int = 256,
) -> Path:
    """Write ``tf.png`` (see the module docstring).

    Args:
        tf: the :class:`~lfnet.transfer.TransferFunction`.
        volume_or_histogram: a :class:`~lfnet.volume.Volume` (its normalised intensities), an array of
            intensities in [0, 1], or a 1-D array of ``bins`` counts over [0, 1].
        path: the PNG to write.
        mapping: how to label the axis (default: the volume's ``meta["intensity"]``; none: 0…1).
        width, height, strip, axis: the image layout in pixels.
        bins: histogram bins.

    Returns:
        The path written.
    """
    from PIL import Image, ImageDraw

    from lfnet.volume import Volume

    if width < 16 or height < strip + axis + 16:
        raise ValueError(f"tf_preview needs width >= 16 and height >= strip + axis + 16; got {width}x{height}")
    if mapping is None and isinstance(volume_or_histogram, Volume):
        mapping = volume_or_histogram.meta.get("intensity")
    panel = height - strip - axis
    img = np.empty((height, width, 3), np.uint8)
    img[:] = _BG
    # histogram bars (log scale), resampled to one value per column
    counts = _histogram(volume_or_histogram, bins)
    logc = np.log1p(counts)
    top = logc.max() if logc.max() > 0 else 1.0
    t = np.linspace(0.0, 1.0, width)
    col_bin = np.minimum((t * bins).astype(int), bins - 1)
    bar_h = np.round(logc[col_bin] / top * (panel - 1)).astype(int)
    rows = np.arange(panel)[:, None]
    bars = rows >= (panel - bar_h)[None, :]
    img[:panel][bars] = _BAR
    # opacity curve: alpha 1 at row 0, 0 at row panel - 1; joined vertically between neighbouring columns
    rgba = tf(t)
    y = np.round((1.0 - rgba[:, 3]) * (panel - 1)).astype(int)
    for j in range(width):
        y0, y1 = (y[j], y[j + 1]) if j + 1 < width else (y[j], y[j])
        lo, hi = min(y0, y1), max(y0, y1)
        img[lo : hi + 1, j] = _CURVE
    # colour strip
    img[panel : panel + strip] = np.round(np.clip(rgba[:, :3], 0, 1) * 255).astype(np.uint8)[None]
    pil = Image.fromarray(img, "RGB")
    draw = ImageDraw.Draw(pil)
    unit = getattr(mapping, "unit", "") if mapping is not None else ""
    for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
        x = int(round(frac * (width - 1)))
        value = float(mapping.inverse(frac)) if mapping is not None else frac
        label = f"{value:.0f}" if mapping is not None and abs(value) >= 10 else f"{value:.3g}"
        if unit and frac == 1.0:
            label += f" {unit}"
        draw.line([(x, panel + strip), (x, panel + strip + 4)], fill=_TEXT)
        tw = draw.textlength(label)
        draw.text((min(max(0, x - tw / 2), width - tw - 1), panel + strip + 6), label, fill=_TEXT)
    name = getattr(tf, "name", "") or "transfer function"
    draw.text((4, 2), name, fill=_TEXT)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pil.save(path, format="PNG")
    return path
