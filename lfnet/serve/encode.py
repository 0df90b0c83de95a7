"""Frame encoding for ``lfnet-serve``: a light field → one quilt image (JPEG with simplejpeg, PNG with Pillow).

The quilt follows :func:`lfnet.lightfield.quilt`: view 0 is the bottom-left tile, views run to the right, then
upwards. The views are quantised exactly as every PNG lfnet writes (:func:`lfnet.images.quantise`: round half to
even of ``255·x``, clamped), so a ``png`` frame decodes to the same bytes as ``quantise`` of the light field.
"""

from __future__ import annotations

import io

import numba
import numpy as np
import torch

__all__ = ["decode_quilt", "encode_image", "encode_quilt", "quilt_u8"]


def quilt_u8(lightfield: torch.Tensor, layout: tuple[int, int]) -> np.ndarray:
    """``[V, 3, H, W]`` floats in [0, 1] → the ``[rows·H, cols·W, 3]`` uint8 quilt for ``layout = (cols, rows)``.

    Raises:
        ValueError: when ``cols · rows`` is not the view count.
    """
    cols, rows = layout
    v, c, h, w = lightfield.shape
    if cols * rows != v or c != 3:
        raise ValueError(f"a {cols}x{rows} quilt holds {cols * rows} RGB views; got {tuple(lightfield.shape)}")
    src = lightfield.detach().to("cpu", torch.float32).contiguous().numpy()
    out = np.empty((rows * h, cols * w, 3), np.uint8)
    _quilt_kernel(src, cols, rows, out)
    return out


@numba.njit(cache=True, parallel=True)
def _quilt_kernel(src, cols, rows, out):  # pragma: no cover - compiled
    # one pass: clamp, 255·x rounded half to even (np.rint, as quantise), and the tile placement; a torch
    # version spent ~75 ms of a 256² 8×8 frame waking its thread pool for each element-wise step
    v, _, h, w = src.shape
    for k in numba.prange(v):
        y0 = (rows - 1 - k // cols) * h  # tile k: quilt column k % cols, quilt row k // cols from the bottom
        x0 = (k % cols) * w
        for y in range(h):
            for x in range(w):
                for ch in range(3):
                    val = min(max(src[k, ch, y, x], np.float32(0.0)), np.float32(1.0)) * np.float32(255.0)
                    out[y0 + y, x0 + x, ch] = np.uint8(np.rint(val))


def encode_image(img: np.ndarray, fmt: str = "jpeg", quality: int = 85) -> bytes:
    """``[H, W, 3]`` (or ``[H, W, 4]``, PNG only) uint8 → ``fmt`` bytes: ``"jpeg"`` at ``quality`` (4:2:0), or lossless
    ``"png"``."""
    if fmt == "jpeg":
        import simplejpeg

        return simplejpeg.encode_jpeg(img, quality=int(quality), colorspace="RGB", colorsubsampling="420")
    if fmt == "png":
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(img, "RGBA" if img.shape[-1] == 4 else "RGB").save(buf, format="PNG", compress_level=1)
        return buf.getvalue()
    raise ValueError(f"format must be 'jpeg' or 'png'; got {fmt!r}")


def encode_quilt(lightfield: torch.Tensor, layout: tuple[int, int], fmt: str = "jpeg", quality: int = 85) -> bytes:
    """The quilt of ``lightfield`` as ``fmt`` (``"jpeg"`` at ``quality``, or lossless ``"png"``) bytes."""
    return encode_image(quilt_u8(lightfield, layout), fmt, quality)


def decode_quilt(data: bytes, layout: tuple[int, int], view_size: tuple[int, int]) -> np.ndarray:
    """The inverse for tests and benchmarks: quilt bytes → ``[V, H, W, 3]`` uint8 views in view order."""
    from PIL import Image

    cols, rows = layout
    w, h = view_size
    img = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    if img.shape[:2] != (rows * h, cols * w):
        raise ValueError(f"quilt is {img.shape[1]}x{img.shape[0]}, expected {cols * w}x{rows * h}")
    tiles = img.reshape(rows, h, cols, w, 3)[::-1].transpose(0, 2, 1, 3, 4)  # [rows from bottom, cols, H, W, 3]
    return np.ascontiguousarray(tiles.reshape(rows * cols, h, w, 3))
