"""The files of one synthesis, written by one function (:func:`save_synthesis`) for ``lfnet-synth``
(:func:`lfnet.synth.run_synthesis`) and for :meth:`lfnet.synthesis.result.SynthesisResult.save` alike.

Files (DESIGN §4, §5): ``views.png`` (the views as a grid), ``reference.png``, ``disparity.png``,
``quilt_qs{C}x{R}a{A}.png`` (with ``display=lkg_*`` at the device's resolution, with its ``.json`` sidecar),
``lightfield.npz``, ``views.gif``, ``viewer.html``, ``recast_mask.png`` (after re-casting), ``tf.png`` and
``timings.json``; with a ground truth (``exact=true``) also ``groundtruth.png``, ``groundtruth.npz`` and
``metrics.json``. ``res`` below is a :class:`~lfnet.synthesis.result.SynthesisResult` (this module sits below it:
the result's ``save`` calls it).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from lfnet.camera import LightFieldCamera
from lfnet.display.tf_preview import tf_preview
from lfnet.images import colour_map, quantise, save_gif, save_png
from lfnet.io.intensity import volume_record
from lfnet.jsonio import write_json
from lfnet.lightfield import quilt, quilt_filename, views_to_grid_image
from lfnet.metrics import lightfield_scores
from lfnet.synthesis.timing import with_total

__all__ = ["WRITERS", "layer_count", "recast_mask_image", "result_record", "save_npz", "save_synthesis",
           "truth_metrics", "write_outputs"]  # fmt: skip


def _lightfield_u8(lf: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(quantise(lf).transpose(0, 2, 3, 1))  # [V, H, W, 3] uint8


def save_synthesis(
    out: Path,
    res,
    camera: LightFieldCamera,
    *,
    tf=None,
    volume=None,
    ground_truth: torch.Tensor | None = None,
    metrics: dict | None = None,
    record: dict | None = None,
    quilt_aspect: float | None = None,
    gif: bool = True,
    display: str | None = None,
) -> list[Path]:
    """Write every file of one synthesis into ``out`` (created); returns the files written.

    Args:
        out: the output folder.
        res, camera: the synthesis and its camera.
        tf, volume: the scene, for ``tf.png`` (the TF over the volume's histogram; left out when either is
            ``None``) and the ``volume`` entry of ``timings.json``.
        ground_truth: ``[V, 3, H, W]`` the exact light field: also ``groundtruth.png``, ``groundtruth.npz`` and
            ``metrics.json`` (:func:`truth_metrics`, or ``metrics`` when the caller has them already).
        record: further ``timings.json`` entries (the command's: ``first_call_ms``, ``full_render``, ``estimate``,
            ``warnings``, ``config``); the entries of :func:`result_record` come first.
        quilt_aspect, gif, display: ``lfnet-synth``'s options of the same names (:func:`write_outputs`).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = write_outputs(out, res, camera, quilt_aspect, gif, display)
    if tf is not None and volume is not None:
        files.append(tf_preview(tf, volume, out / "tf.png"))
    record = {**result_record(res, volume), **(record or {})}
    if ground_truth is not None:
        truth = ground_truth.detach().cpu()
        files.append(save_png(views_to_grid_image(truth, camera.grid, pad=2), out / "groundtruth.png"))
        files.append(save_npz(out / "groundtruth.npz", lightfield=_lightfield_u8(truth)))
        metrics = truth_metrics(res, truth, camera, record) if metrics is None else metrics
        files.append(write_json(out / "metrics.json", metrics))
    files.append(write_json(out / "timings.json", record, default=str))
    return files


def result_record(res, volume=None) -> dict:
    """The ``timings.json`` entries of one synthesis: the stage times and ``total``, ``recast_fraction``,
    ``layer_count``, ``references``, ``recast_cost``, ``device``, ``depth_path``, ``volume``
    (:func:`lfnet.io.intensity.volume_record`) and, when there are, ``predicted``, ``check`` and ``plan``."""
    extra = {"predicted": res.predicted.to_dict()} if getattr(res, "predicted", None) is not None else {}
    if getattr(res, "check", None) is not None:
        extra["check"] = res.check.to_dict()
    if getattr(res, "plan", None) is not None:
        extra["plan"] = res.plan
    return {
        **with_total(res.timings),
        "recast_fraction": res.recast_fraction,
        "layer_count": layer_count(res),
        "references": res.references,
        "recast_cost": res.recast_cost,
        "device": str(res.lightfield.device),
        "depth_path": res.depth_path,
        "volume": volume_record(volume),
        **extra,
    }


def truth_metrics(res, truth: torch.Tensor, camera: LightFieldCamera, timings: dict) -> dict:
    """``metrics.json``: PSNR and SSIM against the exact light field ``truth`` (reference view excluded from the
    means), the speed-up ``full_render / total`` (``None`` when the truth was not timed), the re-cast fraction."""
    scores = lightfield_scores(res.lightfield.cpu(), truth.cpu(), camera.reference_view)
    speedup = timings["full_render"] / timings["total"] if "full_render" in timings else None
    out = {**scores, "speedup": speedup, "recast_fraction": res.recast_fraction,
           "reference_view": camera.reference_view, "grid": list(camera.grid)}  # fmt: skip
    pred = getattr(res, "predicted", None)
    if pred is not None:  # the prediction beside the measurement (DESIGN §7)
        measured = scores["psnr"]["mean"]
        out["predicted"] = {"psnr": pred.psnr, "measured_psnr": measured, "calibration": pred.calibration,
                            "error_db": None if measured is None else pred.psnr - measured}  # fmt: skip
    check = getattr(res, "check", None)
    if check is not None:  # the check beside the measurement (DESIGN §8)
        measured = scores["psnr"]["mean"]
        c = check.to_dict()
        known = measured is not None and c["psnr"] is not None
        out["check"] = {**c, "measured_psnr": measured, "exact": True,
                        "covered": c["low"] <= measured <= c["high"] if known else None,
                        "error_db": c["psnr"] - measured if known else None}  # fmt: skip
    return out


def write_outputs(
    out: Path,
    res,
    camera: LightFieldCamera,
    quilt_aspect: float | None = None,
    gif: bool = True,
    display: str | None = None,
) -> list[Path]:
    """Write the images, arrays and the viewer of one synthesis into ``out``; returns the files written.

    ``display`` (a Looking Glass device name) writes that device's quilt instead of the grid-shaped one. The files
    are encoded side by side on :data:`WRITERS` threads (zlib and Pillow's encoders run without the GIL), each at a
    fast level (:data:`lfnet.images.PNG_LEVEL`; the npz at zlib level 1): the same pixels and arrays as before.
    """
    from concurrent.futures import ThreadPoolExecutor

    from lfnet.display.looking_glass import write_quilt
    from lfnet.display.viewer import write_viewer

    lf, grid = res.lightfield.cpu(), camera.grid
    pix = torch.from_numpy(quantise(lf))  # [V, 3, H, W] uint8: the pixels the files below show, converted once
    jobs = [
        lambda: save_png(views_to_grid_image(pix, grid, pad=2), out / "views.png"),
        lambda: save_png(res.reference, out / "reference.png"),
        lambda: save_png(colour_map(res.disparity[0]), out / "disparity.png"),
    ]
    if display:
        jobs.append(lambda: write_quilt(lf, display, out))
    else:
        aspect = float(quilt_aspect) if quilt_aspect else camera.width / camera.height
        q_cols, q_rows = camera.cols, camera.rows  # the quilt layout matches the grid: no resampling needed
        jobs.append(lambda: save_png(quilt(pix, grid, q_cols, q_rows), out / quilt_filename(q_cols, q_rows, aspect)))
    if gif:
        jobs.append(lambda: save_gif(pix, grid, out / "views.gif"))
    jobs.append(lambda: write_viewer(pix, grid, out / "viewer.html", disparity=res.disparity.cpu()))
    if res.recast_pixels.numel():
        jobs.append(lambda: save_png(recast_mask_image(res, camera), out / "recast_mask.png"))
    jobs.append(lambda: save_npz(
        out / "lightfield.npz",
        lightfield=_lightfield_u8(pix),
        disparity=res.disparity.cpu().numpy().astype(np.float32),
        zbuffer=res.zbuffer.cpu().numpy().astype(np.float32),
        grid=np.array(grid),
        reference_index=np.array(camera.reference_index),
        camera=json.dumps(camera.to_dict()),
    ))  # fmt: skip
    with ThreadPoolExecutor(WRITERS) as pool:
        futures = [pool.submit(job) for job in jobs]
        return [f.result() for f in futures]


#: threads that encode the files of one synthesis at once (:func:`write_outputs`)
WRITERS = max(1, min(4, os.cpu_count() or 1))


def save_npz(path: Path, level: int = 1, **arrays) -> Path:
    """``np.savez_compressed(path, **arrays)`` at zlib level ``level`` (numpy's is 6: 2× slower for the same size
    on a light field): the same zip of ``.npy`` members, which ``np.load`` reads back identically."""
    import zipfile

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)
    return Path(path)


def layer_count(res) -> dict:
    """How many depth layers the reference rays kept: ``{"max": K, "mean": …, "histogram": [rays with 0, 1, …]}``
    (single-depth synthesis: one per ray that met something)."""
    if res.layers is None:
        met = int((res.zbuffer < 1.0).sum())
        return {"max": 1, "mean": met / max(1, res.zbuffer.numel()), "histogram": [res.zbuffer.numel() - met, met]}
    count = res.layers.count.flatten().cpu()
    hist = torch.bincount(count, minlength=res.layers.max_layers + 1)
    return {"max": res.layers.max_layers, "mean": float(count.float().mean()), "histogram": hist.tolist()}


def recast_mask_image(res, camera: LightFieldCamera) -> torch.Tensor:
    """The views grid, dimmed, with the re-cast pixels in magenta (``recast_mask.png``); with several references,
    the pixels that no reference sees reliably (blended score ≥ 1) and that were not re-cast in yellow."""
    V, H, W = camera.n_views, camera.height, camera.width
    mask = torch.zeros(V * H * W, dtype=torch.bool)
    mask[res.recast_pixels] = True
    mask = mask.reshape(V, 1, H, W)
    magenta = torch.tensor([1.0, 0.0, 1.0]).reshape(1, 3, 1, 1)
    img = 0.35 * res.lightfield.cpu()
    if res.blend_score is not None:
        unseen = (res.blend_score.cpu() >= 1.0).reshape(V, 1, H, W)
        img = torch.where(unseen, torch.tensor([1.0, 0.85, 0.0]).reshape(1, 3, 1, 1), img)
    img = torch.where(mask, magenta, img)
    return views_to_grid_image(img, camera.grid, pad=2)
