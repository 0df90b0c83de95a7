"""What ``lfnet-synth`` does, as one library call: build the scene from a config, synthesise, write every file.

:func:`run_synthesis` is the command (``lfnet-synth`` only wraps it). It stands above the floors it ties together:
the config (:mod:`lfnet.config`), the synthesis, the cost checks (:mod:`lfnet.stability`) and the trained networks
(:mod:`lfnet.learn`: ``checkpoint=``, ``mask=learned``), so that none of them imports another upwards. It writes its
files through :func:`lfnet.synthesis.files.save_synthesis`, which
:meth:`lfnet.synthesis.result.SynthesisResult.save` calls too, so the files a user saves from Python are the
command's, byte for byte (``timings.json`` less the command's own entries: its config, the first call's time, the
cost estimate, the warnings); the list of files is in :mod:`lfnet.synthesis.files`.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping

import torch
from omegaconf import OmegaConf

from lfnet.config.hydra import output_dir
from lfnet.config.scene import (
    build_camera,
    build_settings,
    build_synthesis,
    build_tf,
    build_volume,
    describe_volume,
)
from lfnet.display.looking_glass import display_camera
from lfnet.metrics import score_text
from lfnet.render import render
from lfnet.render.prepare import prepare_record
from lfnet.stability.scene_checks import once_each
from lfnet.synthesis.files import layer_count, save_synthesis, truth_metrics
from lfnet.synthesis.pipeline import synthesise
from lfnet.synthesis.recast import parse_recast
from lfnet.synthesis.timing import with_total

__all__ = ["cast_truth", "check_run", "estimate_run", "load_mask_model", "run_synthesis"]


def cast_truth(volume, tf, camera, settings, device, timings: dict) -> torch.Tensor:
    """Ray-cast every view (after a warm-up at full size; a progress bar when it is long), the ground truth of
    ``exact=true``; adds ``full_render`` (ms) to ``timings``."""
    from lfnet.stability.progress import cast_all_views, is_long

    per_view = 1e-3 * (timings.get("render_reference", 0.0) + timings.get("depth_heuristic", 0.0))
    long = is_long(per_view, camera.n_views)  # then the warm-up is one view and the cast shows a progress bar
    render(volume, tf, camera, views="reference" if long else "all", settings=settings, device=device)  # warm-up
    t0 = time.perf_counter()
    truth = cast_all_views(volume, tf, camera, settings, device, per_view if long else None)
    timings["full_render"] = 1e3 * (time.perf_counter() - t0)
    return truth


def _load_model(path: str | None, device):
    if not path:
        return None
    from lfnet.learn.mask import MaskNet
    from lfnet.learn.models import load_network

    net = load_network(path, map_location=device)
    if isinstance(net, MaskNet):
        raise ValueError(
            f"{path} is a learned reliability mask, not a residual network: use mask=learned mask_checkpoint=PATH"
        )
    return net


def load_mask_model(cfg: Mapping, grid: tuple[int, int] | None = None):
    """The learned mask that ``mask=learned mask_checkpoint=PATH`` asks for, or ``None`` for ``mask=analytic``.

    Raises:
        ValueError: an unknown ``mask``, ``mask=learned`` without a checkpoint, without re-casting or for another
            grid, a ``mask_checkpoint`` without ``mask=learned``, or a file that is not a mask checkpoint.
        FileNotFoundError: no file at ``mask_checkpoint``.
    """
    from lfnet.learn.mask import MASKS, load_mask

    mask, path = str(cfg.get("mask") or "analytic"), cfg.get("mask_checkpoint")
    if mask not in MASKS:
        raise ValueError(f"mask must be one of {', '.join(MASKS)}; got {mask!r}")
    if mask == "analytic":
        if path:
            raise ValueError(f"mask_checkpoint={path} is set but mask=analytic: add mask=learned to use it")
        return None
    if not parse_recast(cfg.get("recast", 0)):
        raise ValueError("mask=learned ranks the pixels to re-cast: set recast=F (a fraction) or recast=auto too")
    net = load_mask(path)
    if grid is not None and tuple(net.grid) != tuple(grid):
        raise ValueError(f"the learned mask is for a {net.grid} grid, the camera has {tuple(grid)}")
    return net


def estimate_run(cfg: Mapping, volume, camera, settings):
    """The cost estimate of the run ``cfg`` describes (:func:`lfnet.stability.cost.estimate_synthesis`)."""
    from lfnet.stability.cost import estimate_synthesis
    from lfnet.synthesis.planner import PLAN_RECAST, PLAN_REFERENCES, PROBE_LAYERS
    from lfnet.synthesis.references import AUTO_MAX_FRACTION
    from lfnet.synthesis.settings import parse_layers, parse_references

    recast, refs = parse_recast(cfg.get("recast", 0)), parse_references(cfg.get("references", 1))
    layers = parse_layers(cfg.get("layers", 1))
    # auto and a plan: counted at their caps, the most they may cast
    references = refs if refs != "auto" else max(1, int(AUTO_MAX_FRACTION * camera.n_views))
    if cfg.get("target_psnr") is not None or cfg.get("budget_ms") is not None:
        references = max(references, min(max(PLAN_REFERENCES), max(1, camera.n_views // 4)))
        recast = max(1.0 if recast == "auto" else recast, max(PLAN_RECAST))
        layers = PROBE_LAYERS if layers in (1, "auto") else layers
    layers = PROBE_LAYERS if layers == "auto" else layers
    return estimate_synthesis(volume, camera, settings, exact=bool(cfg.get("exact")), layers=layers,
                              recast=1.0 if recast == "auto" else recast, references=references)  # fmt: skip


def check_run(cfg: Mapping, volume, camera, settings) -> list[str]:
    """Refuse the run in one line when its estimate exceeds a limit (:func:`lfnet.stability.cost.check_cost`), else
    print the scene's warnings once (:mod:`lfnet.stability.scene_checks`) and return them (``timings.json``)."""
    from lfnet.config.scene import memory_fraction
    from lfnet.stability.cost import check_cost
    from lfnet.stability.scene_checks import emit, scene_warnings

    check_cost(estimate_run(cfg, volume, camera, settings), settings.max_samples_per_ray,
               memory_fraction(cfg.get("render")))  # fmt: skip
    return emit(scene_warnings(volume, camera, settings))


def run_synthesis(cfg: Mapping) -> dict:
    """Run the synthesis described by ``cfg`` (``conf/synth.yaml``) and write its outputs; returns a summary
    (``out``, ``timings``, ``depth_path`` and, with ``exact=true``, ``metrics``)."""
    build_synthesis(cfg)  # a bad option fails before the scene is built
    mask_model = load_mask_model(cfg)  # so does a bad mask
    out = output_dir(cfg)
    device = torch.device(cfg.get("device", "cpu"))
    print(f"building the scene ({describe_volume(cfg['volume'])}) ...", flush=True)
    display = cfg.get("display")
    camera = display_camera(display, cfg) if display else build_camera(cfg["camera"])
    volume = build_volume(cfg["volume"], camera=camera).to(device)  # (a pyramid: the level and region it needs)
    tf = build_tf(cfg.get("tf") or {}, volume)
    settings = build_settings(cfg.get("render"))
    warned = check_run(cfg, volume, camera, settings)  # refused here, in one line, when beyond the limits
    model = _load_model(cfg.get("checkpoint"), device)
    if model is not None and tuple(model.grid) != camera.grid:
        raise ValueError(f"the checkpoint's network is for a {model.grid} grid, the camera has {camera.grid}")
    if mask_model is not None and tuple(mask_model.grid) != camera.grid:
        raise ValueError(f"the learned mask is for a {mask_model.grid} grid, the camera has {camera.grid}")

    # the first call compiles the CPU kernels; time a second, warm call as an interactive viewer would see
    # (which also reuses its output buffer for the warp)
    print("synthesising ...", flush=True)
    buf = torch.empty(1, camera.n_views, 3, camera.height, camera.width) if device.type == "cpu" else None
    options = build_synthesis(cfg, mask=mask_model)
    call = functools.partial(synthesise, volume, tf, camera, model=model, settings=options, device=device,
                             warp_out=buf)  # fmt: skip
    with once_each(warned):  # lfnet's own warnings from the two calls: once, one line, recorded
        t0 = time.perf_counter()
        call()
        first_ms = 1e3 * (time.perf_counter() - t0)
        res = call()
    timings = {
        **with_total(res.timings),
        "first_call_ms": first_ms,
        "recast_fraction": res.recast_fraction,
        "layer_count": layer_count(res),
        "references": res.references,
        "recast_cost": res.recast_cost,
        "warnings": warned,
        "estimate": estimate_run(cfg, volume, camera, settings).to_dict(),
        "prepare": prepare_record(volume),  # the volume's preparation stages and the peak so far (DESIGN §7)
    }
    if res.predicted is not None:
        timings["predicted"] = res.predicted.to_dict()
    if res.check is not None:
        timings["check"] = res.check.to_dict()
    if res.plan is not None:
        timings["plan"] = res.plan
    summary = {"out": str(out), "timings": timings, "depth_path": res.depth_path, "tf": tf.name}
    truth = metrics = None
    if cfg.get("exact"):
        print(f"ray-casting all {camera.n_views} views for the ground truth ...", flush=True)
        truth = cast_truth(volume, tf, camera, settings, device, timings)
        metrics = truth_metrics(res, truth, camera, timings)
        summary["metrics"] = {k: metrics[k]["mean"] for k in ("psnr", "ssim")} | {"speedup": metrics["speedup"]}
        summary["scores"] = {k: metrics[k] for k in ("psnr", "ssim")}
    plain_cfg = OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg)
    # the command's entries beside result_record's
    own = ("first_call_ms", "warnings", "estimate", "prepare", "full_render")
    record = {k: timings[k] for k in own if k in timings}
    save_synthesis(out, res, camera, tf=tf, volume=volume, ground_truth=truth, metrics=metrics,
                   record={**record, "device": str(device), "config": plain_cfg},
                   quilt_aspect=cfg.get("quilt_aspect"), gif=bool(cfg.get("gif", True)), display=display)  # fmt: skip
    line = ", ".join(f"{k} {v:.1f} ms" for k, v in with_total(res.timings).items())
    if res.recast_fraction:
        line += f"; re-cast {100 * res.recast_fraction:.2f} % of the pixels"
    print(f"timings: {line}")
    if res.plan is not None:
        c = res.plan["chosen"]
        print(f"plan: references={c['references']} layers={c['layers']} recast={c['recast']:g} "
              f"(predicted {c['predicted_psnr']:.1f} dB in {c['predicted_ms']:.0f} ms): {res.plan['why']}")  # fmt: skip
        for i, r in enumerate(res.plan.get("rounds", [])):
            ck = r["check"] or {}
            got = "exact" if ck.get("psnr") is None else f"checked {ck['psnr']:.1f} dB"
            print(f"  round {i + 1}: references={r['references']} layers={r['layers']} "
                  f"re-cast {100 * r['recast']:.2f} %, {got}, {r['ms']:.0f} ms")  # fmt: skip
    if res.predicted is not None:
        print(f"predicted: PSNR {res.predicted.psnr:.2f} dB against the exact light field "
              f"(calibration {res.predicted.calibration})")  # fmt: skip
    if res.check is not None:
        print(res.check.text())
    if res.plan is not None and res.plan.get("reached") is False:
        print(f"plan: the target was not reached: {res.plan['warnings'][-1]}")
    if "metrics" in summary:
        m = summary["scores"]
        print(f"vs ray-cast: PSNR {score_text(m['psnr'], ' dB')}, SSIM {score_text(m['ssim'], fmt='.4f')}, "
              f"speed-up {summary['metrics']['speedup']:.1f}x")  # fmt: skip
    print(f"wrote {out}")
    return summary
