"""The page's WebGL2 warp read back from Chromium and the Python warp of the same input, for the slow page tests
and ``scripts/bench_serve.py`` (``agreement_db``); the server's own splat of a pose (``server_views``), for the
page's splat against it (``splat_agreement_db``)."""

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


def _halves(text: str, shape) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), "<f2").reshape(shape).astype(np.float32)


def page_inputs(drv) -> tuple[dict, list[dict]]:
    """``(reference, inputs)``: the page's held reference (grid, layers, nearest, refineSteps, background, size,
    layerWarp, merge) and, per reference, its grid position, ``rgba [K, H, W, 4]`` uint8 as the shader reads it,
    ``disparity [K, H, W]`` float32 (the half floats it received) and, with layers, the splat's ``span [K, 2, H,
    W]`` float32, ``count [H, W]`` and ``range``."""
    ref = drv.execute_script(
        "const r = lfServe.reference; return {width: r.width, height: r.height, grid: r.grid, layers: r.layers,"
        " nearest: r.nearest, refineSteps: r.refineSteps, background: r.background, layerWarp: r.layerWarp,"
        " merge: r.merge}"
    )
    W, H, K = ref["width"], ref["height"], ref["layers"]
    inputs = []
    for r in drv.execute_script("return lfServe.readInputs()"):
        rgba = np.stack([_bytes(c).reshape(H, W, 4) for c in r["colors"]])
        disp = np.stack([_halves(d, (H, W)) for d in r["disparities"]])
        item = {"pos": tuple(r["pos"]), "rgba": rgba, "disparity": disp}
        if r.get("count"):
            item["span"] = np.stack([_halves(d, (2, H, W)) for d in r["spans"]])
            item["count"] = _bytes(r["count"]).reshape(H, W)
            item["range"] = r["range"]
        inputs.append(item)
    assert all(i["rgba"].shape[0] == K for i in inputs)
    return ref, inputs


def page_views(drv, ref: dict, count: int | None = None, method: str | None = None, timed: bool = False):
    """Every view as the page's shader warps it (``readPixels``): ``[V, H, W, 3]`` uint8; with ``count``, that many
    views spread over the grid, as ``{"index": [...], "pixels": [n, H, W, 3]}``. ``method``: the layered warp
    (``"splat"`` or ``"backward"``; default: what the page would show). ``timed``: also ``ms``, each view's draw
    and read-back in the page."""
    W, H = ref["width"], ref["height"]
    V = ref["grid"][0] * ref["grid"][1]
    index = list(range(V)) if count is None else sorted({round(i * (V - 1) / max(1, count - 1)) for i in range(count)})
    arg = "undefined" if method is None else f"'{method}'"
    pixels, ms = [], []
    for v in index:
        text, t = drv.execute_script(f"const t0 = performance.now(); const px = lfServe.readView({v}, {arg});"
                                     " return [px, performance.now() - t0]")  # fmt: skip
        pixels.append(_bytes(text).reshape(H, W, 4)[..., :3])
        ms.append(t)
    pixels = np.stack(pixels)
    if count is None and not timed:
        return pixels
    return {"index": index, "pixels": pixels, **({"ms": ms} if timed else {})}


def python_views(ref: dict, inputs: list[dict], method: str = "backward") -> torch.Tensor:
    """``[V, 3, H, W]`` float: the same views by :func:`warp_light_field` (one layer) or the layered warp
    (layers: its backward method reading every slot, or its ``"splat"`` with the splat's inputs as the page
    received them), each view from its nearest reference, as the page does."""
    grid = tuple(ref["grid"])
    V = grid[0] * grid[1]
    out = torch.empty(V, 3, ref["height"], ref["width"])
    per_ref = []
    for r in inputs:
        f = torch.from_numpy(r["rgba"].astype(np.float32) / 255.0).permute(0, 3, 1, 2)  # [K, 4, H, W]
        d = torch.from_numpy(r["disparity"])[:, None]  # [K, 1, H, W]
        if f.shape[0] == 1:
            lf = warp_light_field(f[:, :3], d, grid=grid, ref_index=r["pos"], refine_steps=ref["refineSteps"])[0]
        elif method == "splat":
            K, _, H, W = f.shape
            ones = torch.ones(1, K, 1, H, W)
            count = torch.from_numpy(r["count"].astype(np.int32))[None, None]
            layers = Layers(colour=f[None, :, :3], alpha=f[None, :, 3:], depth=ones, near=ones, far=ones, count=count)
            lf = warp_layers(layers, d, grid, r["pos"], ref["refineSteps"], tuple(ref["background"]), method="splat",
                             span=torch.from_numpy(r["span"]), merge=float(ref["merge"]))  # fmt: skip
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


def server_views(url: str, pose: dict, settings: dict) -> np.ndarray:
    """``[V, H, W, 3]`` uint8: the server's own warp frame of ``pose`` with ``settings`` (its splat, for layers),
    lossless (``format=png``), through a client of its own in server-warp mode."""
    import json

    from websockets.sync.client import connect

    from lfnet.serve.encode import decode_quilt

    with connect(url.replace("http://", "ws://") + "ws?warp=server", max_size=1 << 28, open_timeout=60) as ws:
        ws.send(json.dumps({"type": "settings", "format": "png", "recast": 0, "exact": False, **settings, "seq": 1}))
        ws.send(json.dumps({"type": "camera", **pose, "seq": 2}))
        while True:
            header = json.loads(ws.recv(timeout=600))
            if header["type"] == "error":
                raise RuntimeError(header["message"])
            if header["type"] != "frame":
                continue
            data = ws.recv(timeout=600)
            if header["seq"] == 2 and header["stage"] == "warp":
                q = header["quilt"]
                return decode_quilt(data, (q["cols"], q["rows"]), (header["width"], header["height"]))
