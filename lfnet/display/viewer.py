"""``viewer.html``: one self-contained page to look through a light field in any browser.

The views are embedded as PNG data URIs (no network, no other file; it works from ``file://``). Drag on the
picture (mouse, pen or touch: pointer events), or press the arrow keys, to move through the views; the view
index ``view i / V (row r, col c)`` is shown under it. Dragging to the right moves to higher columns (the
camera moves right), dragging down to higher rows; one grid step per ``width / cols`` (``height / rows``)
pixels dragged, so a drag across the picture sweeps the whole grid. ``Home`` goes back to the reference view.

With a ``disparity`` the page also has a **refocus** slider: shift-and-add over all views, focused on the
plane whose disparity (pixels per grid step) the slider sets — :func:`shift_and_add` is the same computation
in numpy (the test compares the two pixel for pixel).

Hooks for tests and scripts: ``window.lfViewer`` has ``view`` (the shown index), ``setView(i)``,
``refocus(s)`` and ``ready`` (true once all views are decoded); ``document.body.dataset.view`` mirrors
``view``.
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np
import torch

from lfnet.images import PNG_LEVEL, quantise
from lfnet.lightfield import check_lightfield, reference_index

__all__ = ["notebook_html", "shift_and_add", "view_picking_script", "viewer_html", "write_viewer"]


def _png_data_uri(img: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img, "RGB").save(buf, format="PNG", compress_level=PNG_LEVEL)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _png_data_uris(views: np.ndarray, workers: int = 2) -> list[str]:
    """Every view's data URI, encoded on ``workers`` threads (zlib runs without the GIL)."""
    if workers <= 1 or len(views) < 4:
        return [_png_data_uri(img) for img in views]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(_png_data_uri, views))


def _to_uint8_views(lightfield) -> np.ndarray:
    return np.ascontiguousarray(quantise(lightfield).transpose(0, 2, 3, 1))  # [V, H, W, 3]


def shift_and_add(views: np.ndarray, grid: tuple[int, int], shift: float, ref: tuple[int, int] | None = None):
    """Synthetic-aperture refocus: ``out(x, y) = mean_v view_v(x − s·Δcol_v, y − s·Δrow_v)``.

    Args:
        views: ``[V, H, W, 3]`` uint8 views (or ``[V, 3, H, W]`` floats in [0, 1], converted the same way
            :func:`write_viewer` converts them).
        grid: ``(rows, cols)``.
        shift: ``s``, the disparity (pixels per grid step) brought into focus; shifts are rounded to whole
            pixels, coordinates clamped to the border (as the backward warp does).
        ref: reference ``(row, col)``; default :func:`lfnet.lightfield.reference_index`.

    Returns:
        ``[H, W, 3]`` uint8, ``floor(sum / V + 0.5)`` — exactly what ``viewer.html`` draws.

    Convention:
        A point at reference pixel ``p`` with disparity ``d`` appears in view ``(Δcol, Δrow)`` at
        ``p − d·(Δcol, Δrow)`` (the warp samples the reference at ``x + d·Δcol``), so reading each view at
        ``x − s·Δcol`` aligns the points with ``d = s``.
    """
    arr = np.asarray(views)
    if arr.ndim == 4 and arr.shape[1] == 3 and arr.dtype != np.uint8:
        arr = _to_uint8_views(torch.as_tensor(arr))
    v, h, w, _ = arr.shape
    rows, cols = grid
    if v != rows * cols:
        raise ValueError(f"{v} views do not match the grid {rows}x{cols}")
    r0, c0 = reference_index(grid) if ref is None else ref
    acc = np.zeros((h, w, 3), np.float64)
    ys, xs = np.arange(h), np.arange(w)
    for i in range(v):
        r, c = divmod(i, cols)
        sx, sy = _round_half_up(shift * (c - c0)), _round_half_up(shift * (r - r0))
        yy = np.clip(ys - sy, 0, h - 1)
        xx = np.clip(xs - sx, 0, w - 1)
        acc += arr[i][yy][:, xx]
    return np.floor(acc / v + 0.5).astype(np.uint8)


def view_picking_script() -> str:
    """``static/lfpick.js``: how a pointer, a key or a drag picks a view and where a view sits in a quilt — the
    one script that ``viewer.html`` (inlined) and the ``lfnet-serve`` page (served) share."""
    return (Path(__file__).with_name("static") / "lfpick.js").read_text(encoding="utf-8")


def _round_half_up(x: float) -> int:
    """JavaScript's ``Math.round`` (halves go up)."""
    return int(np.floor(x + 0.5))


def write_viewer(
    lightfield,
    grid: tuple[int, int],
    path,
    disparity=None,
    *,
    title: str = "lfnet light field",
    ref: tuple[int, int] | None = None,
) -> Path:
    """Write ``viewer.html`` (see the module docstring).

    Args:
        lightfield: ``[V, 3, H, W]`` in [0, 1] (tensor or array; or uint8 pixels, :func:`lfnet.images.quantise`),
            lfnet's view order.
        grid: ``(rows, cols)``; a Looking Glass sweep is ``(1, N)``.
        path: the HTML file to write (its folder is created).
        disparity: optional ``[1, H, W]`` / ``[H, W]`` reference disparity in pixels per grid step; enables
            the refocus slider over its range (2nd to 98th percentile, widened to include 0).
        title: the page title.
        ref: reference ``(row, col)``; default ``(rows // 2, cols // 2)``.

    Returns:
        The path written.
    """
    page = viewer_html(lightfield, grid, disparity, title=title, ref=ref)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page, encoding="utf-8")
    return path


def viewer_html(
    lightfield,
    grid: tuple[int, int],
    disparity=None,
    *,
    title: str = "lfnet light field",
    ref: tuple[int, int] | None = None,
    display_width: int | None = None,
) -> str:
    """The page of :func:`write_viewer` as a string (its arguments are the same); ``display_width`` draws the
    picture that many CSS pixels wide (pixelated; default: one CSS pixel per view pixel), which a notebook cell
    (:func:`notebook_html`) uses to show small views large enough to drag."""
    lf = lightfield if isinstance(lightfield, torch.Tensor) else torch.as_tensor(np.asarray(lightfield))
    rows, cols = check_lightfield(lf, grid, batched=False)
    views = _to_uint8_views(lf)
    h, w = views.shape[1:3]
    r0, c0 = reference_index(grid) if ref is None else (int(ref[0]), int(ref[1]))
    refocus = None
    if disparity is not None:
        d = np.asarray(disparity.detach().cpu() if isinstance(disparity, torch.Tensor) else disparity, np.float64)
        d = d[np.isfinite(d)]
        lo, hi = (float(q) for q in np.percentile(d, [2, 98])) if d.size else (0.0, 0.0)
        lo, hi = min(lo, 0.0), max(hi, 0.0)
        if hi - lo < 1e-6:
            lo, hi = lo - 1.0, hi + 1.0
        refocus = {"min": round(lo, 3), "max": round(hi, 3)}
    config = {
        "rows": rows,
        "cols": cols,
        "width": w,
        "height": h,
        "ref": [r0, c0],
        "refocus": refocus,
        "views": _png_data_uris(views),
    }
    style = "" if display_width is None else f"  #lf {{ width: {int(display_width)}px; }}\n"
    return (_TEMPLATE.replace("__TITLE__", html.escape(title)).replace("__STYLE__", style)
            .replace("__LFPICK__", view_picking_script()).replace("__CONFIG__", json.dumps(config)))  # fmt: skip


def notebook_html(lightfield, grid: tuple[int, int], disparity=None, *, ref: tuple[int, int] | None = None,
                  min_width: int = 320, max_width: int = 720) -> str:  # fmt: skip
    """The viewer page (:func:`viewer_html`) inside an ``<iframe srcdoc=...>``, for a Jupyter cell's
    ``_repr_html_``: self-contained (the views are data URIs, the script inlined; nothing is fetched), and its
    ids, styles and ``window.lfViewer`` stay inside the frame, so several results can be shown in one notebook.
    The picture is drawn ``min_width``–``max_width`` CSS pixels wide (whole multiples of the view width where
    the views are small)."""
    lf = lightfield if isinstance(lightfield, torch.Tensor) else torch.as_tensor(np.asarray(lightfield))
    h, w = int(lf.shape[-2]), int(lf.shape[-1])
    width = w * max(1, -(-min_width // w)) if w < min_width else w
    width = min(width, max_width)
    height = round(h * width / w)
    page = viewer_html(lf, grid, disparity, ref=ref, display_width=width)
    # the page's margins (1em) and its bar under the picture, which wraps to up to three lines in a narrow frame
    frame_w, frame_h = max(width + 32, 480), height + 150
    return (f'<iframe srcdoc="{html.escape(page, quote=True)}" width="{frame_w}" height="{frame_h}" '
            'style="border: 0; background: #111;" title="lfnet light field"></iframe>')  # fmt: skip


_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>__TITLE__</title>
<style>
  body { background: #111; color: #ddd; font: 14px sans-serif; margin: 1em; }
  #lf { display: block; max-width: 100%; height: auto; touch-action: none; cursor: grab;
        image-rendering: pixelated; background: #000; }
  #lf.dragging { cursor: grabbing; }
  #bar { margin-top: .5em; display: flex; gap: 1.5em; align-items: center; flex-wrap: wrap; }
  #info { font-variant-numeric: tabular-nums; }
__STYLE__</style>
</head>
<body>
<canvas id="lf" tabindex="0"></canvas>
<div id="bar">
  <span id="info">loading…</span>
  <label id="refocus-box" hidden><input type="checkbox" id="refocus-on"> refocus
    <input type="range" id="refocus" step="0.05"> <span id="refocus-value"></span> px/step</label>
  <span>drag, arrow keys or swipe to move; Home: reference view</span>
</div>
<script>
__LFPICK__
</script>
<script>
"use strict";
(function () {
  const cfg = __CONFIG__;
  const canvas = document.getElementById("lf");
  const info = document.getElementById("info");
  const ctx = canvas.getContext("2d", { willReadFrequently: true });
  canvas.width = cfg.width; canvas.height = cfg.height;
  const n = cfg.rows * cfg.cols;
  const images = new Array(n);
  let pixels = null;  // per-view RGBA arrays, decoded on first refocus
  const state = { view: cfg.ref[0] * cfg.cols + cfg.ref[1], ready: false, focus: null };
  const api = window.lfViewer = {
    get view() { return state.view; }, get ready() { return state.ready; },
    setView: setView, refocus: refocus,
  };

  function show() {
    const r = Math.floor(state.view / cfg.cols), c = state.view % cfg.cols;
    if (state.focus === null) {
      ctx.drawImage(images[state.view], 0, 0);
      info.textContent = "view " + state.view + " / " + n + " (row " + r + ", col " + c + ")";
    } else {
      info.textContent = "refocused at " + state.focus.toFixed(2) + " px/step (all " + n + " views)";
    }
    document.body.dataset.view = String(state.view);
  }
  function setView(i) {
    state.view = Math.max(0, Math.min(n - 1, i | 0));
    state.focus = null;
    const box = document.getElementById("refocus-on");
    if (box) box.checked = false;
    show();
  }
  function decodeAll() {
    if (pixels) return;
    const off = document.createElement("canvas");
    off.width = cfg.width; off.height = cfg.height;
    const octx = off.getContext("2d", { willReadFrequently: true });
    pixels = images.map(function (img) {
      octx.clearRect(0, 0, cfg.width, cfg.height);
      octx.drawImage(img, 0, 0);
      return octx.getImageData(0, 0, cfg.width, cfg.height).data;
    });
  }
  function refocus(s) {
    decodeAll();
    const W = cfg.width, H = cfg.height;
    const acc = new Float64Array(W * H * 3);
    for (let v = 0; v < n; v++) {
      const r = Math.floor(v / cfg.cols), c = v % cfg.cols;
      const sx = Math.round(s * (c - cfg.ref[1])), sy = Math.round(s * (r - cfg.ref[0]));
      const src = pixels[v];
      for (let y = 0; y < H; y++) {
        const yy = Math.min(H - 1, Math.max(0, y - sy));
        for (let x = 0; x < W; x++) {
          const xx = Math.min(W - 1, Math.max(0, x - sx));
          const o = (y * W + x) * 3, p = (yy * W + xx) * 4;
          acc[o] += src[p]; acc[o + 1] += src[p + 1]; acc[o + 2] += src[p + 2];
        }
      }
    }
    const out = ctx.createImageData(W, H);
    for (let i = 0, j = 0; i < W * H * 3; i += 3, j += 4) {
      out.data[j] = Math.floor(acc[i] / n + 0.5);
      out.data[j + 1] = Math.floor(acc[i + 1] / n + 0.5);
      out.data[j + 2] = Math.floor(acc[i + 2] / n + 0.5);
      out.data[j + 3] = 255;
    }
    ctx.putImageData(out, 0, 0);
    state.focus = s;
    show();
  }

  // dragging: pointer events cover mouse, pen and touch
  let drag = null;
  canvas.addEventListener("pointerdown", function (e) {
    const rect = canvas.getBoundingClientRect();
    drag = { x: e.clientX, y: e.clientY, view: state.view,
             stepX: rect.width / cfg.cols, stepY: rect.height / cfg.rows };
    canvas.setPointerCapture(e.pointerId);
    canvas.classList.add("dragging");
    canvas.focus();
    e.preventDefault();
  });
  canvas.addEventListener("pointermove", function (e) {
    if (!drag) return;
    const i = LFPick.dragView(cfg, drag.view, e.clientX - drag.x, e.clientY - drag.y, drag.stepX, drag.stepY);
    if (i !== state.view || state.focus !== null) setView(i);
  });
  function endDrag(e) {
    if (!drag) return;
    drag = null;
    canvas.classList.remove("dragging");
  }
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  window.addEventListener("keydown", function (e) {
    const i = LFPick.keyView(cfg, state.view, e.key, cfg.ref);
    if (i !== null) { setView(i); e.preventDefault(); }
  });

  if (cfg.refocus) {
    const box = document.getElementById("refocus-box");
    const slider = document.getElementById("refocus");
    const on = document.getElementById("refocus-on");
    const label = document.getElementById("refocus-value");
    box.hidden = false;
    slider.min = cfg.refocus.min; slider.max = cfg.refocus.max; slider.value = 0;
    label.textContent = "0.00";
    function apply() {
      label.textContent = Number(slider.value).toFixed(2);
      if (on.checked) refocus(Number(slider.value)); else setView(state.view);
    }
    slider.addEventListener("input", function () { on.checked = true; apply(); });
    on.addEventListener("change", apply);
  }

  let loaded = 0;
  cfg.views.forEach(function (uri, i) {
    const img = new Image();
    img.onload = function () {
      loaded += 1;
      if (loaded === n) { state.ready = true; show(); }
    };
    img.src = uri;
    images[i] = img;
  });
})();
</script>
</body>
</html>
"""
