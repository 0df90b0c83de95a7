"""The page's WebGL2 warp read back from Chromium and the Python warp of the same input, for the slow page tests
and ``scripts/bench_serve.py`` (``agreement_db``)."""

from __future__ import annotations

import base64
import math

import numpy as np
import torch

from lfnet.render.layers import Layers
from lfnet.synthesis.layered_warp import warp_layers
from lfnet.synthesis.warp import warp_light_field


def _bytes(text: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), np.uint8)


def page_inputs(drv) -> tuple[dict, list[dict]]:
    """``(reference, inputs)``: the page's held reference (grid, layers, nearest, refineSteps, background, size)
    and, per reference, its grid position, ``rgba [K, H, W, 4]`` uint8 as the shader reads it and
    ``disparity [K, H, W]`` float32 (the half floats it received)."""
    ref = drv.execute_script(
        "const r = lfServe.reference; return {width: r.width, height: r.height, grid: r.grid, layers: r.layers,"
        " nearest: r.nearest, refineSteps: r.refineSteps, background: r.background}"
    )
    W, H, K = ref["width"], ref["height"], ref["layers"]
    inputs = []
    for r in drv.execute_script("return lfServe.readInputs()"):
        rgba = np.stack([_bytes(c).reshape(H, W, 4) for c in r["colors"]])
        disp = np.stack([np.frombuffer(base64.b64decode(d), "<f2").reshape(H, W).astype(np.float32)
                         for d in r["disparities"]])  # fmt: skip
        inputs.append({"pos": tuple(r["pos"]), "rgba": rgba, "disparity": disp})
    assert all(i["rgba"].shape[0] == K for i in inputs)
    return ref, inputs


def page_views(drv, ref: dict, count: int | None = None):
    """Every view as the page's shader warps it (``readPixels``): ``[V, H, W, 3]`` uint8; with ``count``, that many
    views spread over the grid, as ``{"index": [...], "pixels": [n, H, W, 3]}``."""
    W, H = ref["width"], ref["height"]
    V = ref["grid"][0] * ref["grid"][1]
    index = list(range(V)) if count is None else sorted({round(i * (V - 1) / max(1, count - 1)) for i in range(count)})
    pixels = np.stack([_bytes(drv.execute_script(f"return lfServe.readView({v})")).reshape(H, W, 4)[..., :3]
                       for v in index])  # fmt: skip
    return pixels if count is None else {"index": index, "pixels": pixels}


def python_views(ref: dict, inputs: list[dict]) -> torch.Tensor:
    """``[V, 3, H, W]`` float: the same views by :func:`warp_light_field` (one layer) or the layered warp's backward
    method (layers), each view from its nearest reference, as the page does."""
    grid = tuple(ref["grid"])
    V = grid[0] * grid[1]
    out = torch.empty(V, 3, ref["height"], ref["width"])
    per_ref = []
    for r in inputs:
        f = torch.from_numpy(r["rgba"].astype(np.float32) / 255.0).permute(0, 3, 1, 2)  # [K, 4, H, W]
        d = torch.from_numpy(r["disparity"])[:, None]  # [K, 1, H, W]
        if f.shape[0] == 1:
            lf = warp_light_field(f[:, :3], d, grid=grid, ref_index=r["pos"], refine_steps=ref["refineSteps"])[0]
        else:
            K, _, H, W = f.shape
            ones = torch.ones(1, K, 1, H, W)
            layers = Layers(colour=f[None, :, :3], alpha=f[None, :, 3:], depth=ones, near=ones, far=ones,
                            count=torch.full((1, 1, H, W), K, dtype=torch.int32))  # fmt: skip
            lf = warp_layers(layers, d, grid, r["pos"], ref["refineSteps"], tuple(ref["background"]),
                             method="backward")  # fmt: skip
        per_ref.append(lf)
    for v in range(V):
        out[v] = per_ref[ref["nearest"][v]][v]
    return out


def agreement_db(page: np.ndarray, python: torch.Tensor, skip=()) -> tuple[float, float]:
    """``(mean PSNR over the views not in skip, largest difference in 1/255)`` of the page's views against the
    Python warp's (quantised as the page's framebuffer is); an identical view counts as 99 dB."""
    want = np.clip(np.rint(python.permute(0, 2, 3, 1).numpy() * 255.0), 0, 255)
    got = page.astype(np.float64)
    scores = []
    for v in range(page.shape[0]):
        if v in skip:
            continue
        mse = float(np.mean(((got[v] - want[v]) / 255.0) ** 2))
        scores.append(99.0 if mse == 0 else min(99.0, 10 * math.log10(1.0 / mse)))
    return float(np.mean(scores)), float(np.abs(got - want).max())
