"""The ``reference`` frame of ``lfnet-serve`` (DESIGN §7): the reference view(s) of a pose and everything the page's
warp (``static/warp.js``) needs to warp them itself, so that the server only ray-casts.

A reference frame is one JSON header and one binary message per entry of its ``payloads``, in that order: for
each reference (``reference_views``, ascending) and each of its layers, its colour, then its disparity (with
layers, then its span); with layers, each reference's layer count after its layers.

- **colour**: one layer (``layers = 1``): the reference view's RGB as JPEG (``quality``) or PNG, quantised as
  every image lfnet writes (:func:`lfnet.images.quantise`); several layers: each layer's premultiplied colour
  and opacity as an RGBA PNG (opacity cannot go through JPEG).
- **disparity**: ``f16``, little-endian IEEE half, row-major, top row first, deflated (``"encoding":
  "deflate"``, zlib's format: the page inflates it with the browser's ``DecompressionStream``). Half precision
  places a read to within ~0.002 px per grid step at a disparity of 4 px; background rays hold the far plane's
  disparity, which compresses to almost nothing.

The header's ``warp`` holds what the page needs beyond the pixels: the grid and its reference position, each
reference's grid position and each view's nearest reference, the refinement steps, the layered warp's method
(``layer_warp``: the server's, which the page's splat reproduces), its ``merge`` slack (disparity per grid step),
each reference's range of layer disparities (``ranges``: where the page's splat looks for what lands on a pixel)
and the background, the depth model ``d = alpha / Z_e − beta`` (so that the page can turn disparity back into depth to
re-project a reference to a new pose), and the pose's reference camera.
"""

from __future__ import annotations

import time
import zlib

import numpy as np

from lfnet.camera import LightFieldCamera
from lfnet.images import quantise

from .encode import encode_image
from .scene import ReferenceCast

__all__ = ["camera_dict", "depth_model", "encode_reference", "reference_header"]

#: what the page's shader implements (lfnet.synthesis.warp's convention; the layered warp's splat and backward method)
CONVENTION = ("novel(x, y) = ref(x + d·(col − c_ref), y + d·(row − r_ref)), bilinear, coordinates clamped to the "
              "border; d read at the novel pixel, then refine_steps times at the estimate")  # fmt: skip


def depth_model(cam: LightFieldCamera) -> dict[str, float]:
    """``{"alpha", "beta"}`` with ``d = alpha / Z_e − beta`` (pixels per grid step; eqs. 2–3 with ``f`` in pixels)."""
    alpha = cam.baseline * cam.focal_px
    beta = 0.0 if cam.convergence is None else cam.baseline * cam.focal_px / cam.convergence
    return {"alpha": float(alpha), "beta": float(beta)}


def camera_dict(cam: LightFieldCamera) -> dict:
    """The camera as the page's re-projection reads it: the reference view's eye and basis, the field of view
    (``tan`` of the half angles), near, far, baseline, convergence and size."""

    def vec(v):
        return [float(x) for x in np.asarray(v, dtype=np.float64)]

    return {"eye": vec(cam.eye), "target": vec(cam.target), "right": vec(cam.right), "up": vec(cam.true_up),
            "forward": vec(cam.forward), "tan_half_fov_x": float(cam.tan_half_fov_x),
            "tan_half_fov_y": float(cam.tan_half_fov_y), "near": float(cam.near), "far": float(cam.far),
            "baseline": float(cam.baseline), "focal_px": float(cam.focal_px),
            "convergence": None if cam.convergence is None else float(cam.convergence),
            "width": cam.width, "height": cam.height}  # fmt: skip


def _colour(rgba: np.ndarray, layered: bool, fmt: str, quality: int) -> tuple[str, bytes]:
    """One layer ``[4, H, W]`` float → ``(format, bytes)`` (layers: RGBA PNG, opacity cannot go through JPEG)."""
    if layered:
        return "png", encode_image(np.ascontiguousarray(quantise(rgba).transpose(1, 2, 0)), "png")
    return fmt, encode_image(np.ascontiguousarray(quantise(rgba[:3]).transpose(1, 2, 0)), fmt, quality)


def _disparity(d: np.ndarray) -> bytes:
    return zlib.compress(np.ascontiguousarray(d, dtype="<f2").tobytes(), 1)


def _ranges(cast: ReferenceCast) -> list[list[float]]:
    """Per reference, ``[lo, hi]`` of the half-precision disparities its used layers are splatted by (the page's
    bound on where a pixel's fragments come from); ``[0, 0]`` for a reference whose rays met nothing."""
    out = []
    for i in range(len(cast.views)):
        d = cast.disparity[i].numpy().astype("<f2").astype(np.float32)  # [K, H, W], as the page receives them
        used = np.arange(d.shape[0])[:, None, None] < cast.count[i].numpy()[None]
        out.append([float(d[used].min()), float(d[used].max())] if used.any() else [0.0, 0.0])
    return out


def encode_reference(cast: ReferenceCast, fmt: str = "jpeg", quality: int = 85,
                     splat: bool = True) -> tuple[list[dict], list[bytes]]:  # fmt: skip
    """The payload descriptions and bytes of ``cast`` (module docstring), in the order they are sent; ``splat``:
    with layers, the splat's spans and counts too (not when the server's layered warp is the backward one)."""
    rgba = cast.rgba.numpy()
    disp = cast.disparity.numpy()
    layered = cast.layers > 1
    splat = layered and splat
    entries, blobs = [], []
    for i in range(len(cast.views)):
        for k in range(cast.layers):
            kind, data = _colour(rgba[i, k], layered, fmt, quality)
            entries.append({"kind": "color", "reference": i, "layer": k, "format": kind, "bytes": len(data)})
            blobs.append(data)
            data = _disparity(disp[i, k])
            entries.append({"kind": "disparity", "reference": i, "layer": k, "format": "f16", "encoding": "deflate",
                            "bytes": len(data)})  # fmt: skip
            blobs.append(data)
            if splat:
                data = _disparity(cast.span[i, k].numpy())
                entries.append({"kind": "span", "reference": i, "layer": k, "format": "f16", "encoding": "deflate",
                                "bytes": len(data)})  # fmt: skip
                blobs.append(data)
        if splat:
            data = zlib.compress(np.ascontiguousarray(cast.count[i].numpy(), dtype=np.uint8).tobytes(), 1)
            entries.append({"kind": "count", "reference": i, "layer": None, "format": "u8", "encoding": "deflate",
                            "bytes": len(data)})  # fmt: skip
            blobs.append(data)
    return entries, blobs


def reference_header(cast: ReferenceCast, *, refine_steps: int, background, fmt: str, quality: int,
                     layer_warp: str = "splat", merge: float = 0.0,
                     extra: dict | None = None) -> tuple[dict, list[bytes]]:  # fmt: skip
    """``(header, payloads)`` of a reference frame (DESIGN §7) without ``id``, ``seq`` and ``camera`` (the
    session adds them); ``layer_warp`` and ``merge`` (disparity per grid step): the server's layered warp, which
    the page reproduces."""
    t0 = time.perf_counter()
    entries, blobs = encode_reference(cast, fmt, quality, splat=layer_warp == "splat")
    cam = cast.camera
    cols = cam.cols
    warp = {
        "convention": CONVENTION,
        "grid": [cam.rows, cols],
        "ref_index": list(cam.reference_index),
        "positions": [[v // cols, v % cols] for v in cast.views],
        "nearest": list(cast.nearest),
        "refine_steps": int(refine_steps),
        "layer_warp": layer_warp if cast.layers > 1 else None,
        "merge": float(merge),
        "ranges": _ranges(cast) if cast.layers > 1 and layer_warp == "splat" else None,
        "background": [float(c) for c in background],
        "depth": depth_model(cam),
        "view": camera_dict(cam),
    }
    ms = {**cast.ms, "encode": 1e3 * (time.perf_counter() - t0)}
    header = {"type": "frame", "stage": "reference", "rows": cam.rows, "cols": cols, "width": cam.width,
              "height": cam.height, "reference_views": list(cast.views), "layers": cast.layers, "warp": warp,
              "payloads": entries, "lod": dict(cast.lod), "ms": ms, **(extra or {})}  # fmt: skip
    return header, blobs
