"""The timing breakdown of the paper's Table 1 per method, next to ray-casting the full light field.

The scene of a data-set sample is rebuilt from its ids (``scenes``: a callable ``(manifest, item, cache) →
(volume, tf, render_kwargs)``, by default ``data_gen.scenes.dataset_scene`` through ``conf/eval.yaml``'s
``timing.scenes`` target), so the times are those of the light fields that were scored. All numbers of one call
come from one run on one machine: medians over ``repeats`` calls after a warm-up. Every stage has the one
definition of :mod:`lfnet.synthesis.timing` (each method is timed as :func:`lfnet.synthesis.pipeline.synthesise`
runs it); ``full_render`` ray-casts every view with the same settings, ``speedup`` = full / total.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import torch

from lfnet.render import render
from lfnet.synthesis.pipeline import time_synthesis
from lfnet.synthesis.timing import STAGE_KEYS, median_ms

__all__ = ["stage_times", "time_methods"]


@torch.no_grad()
def stage_times(
    volume,
    tf,
    camera,
    methods: Sequence,
    models: Mapping,
    settings,
    device: torch.device,
    repeats: int = 3,
    cnn_repeats: int | None = None,
    backend: str = "auto",
) -> dict:
    """Median stage times (ms) of each method on one scene, and of ray-casting the whole light field.

    Returns:
        ``{"methods": {name: {stage: ms, "total": ms, "full_render": ms, "speedup": x}}, "full_render": ms}``.
    """
    buf = torch.empty(1, camera.n_views, 3, camera.height, camera.width) if device.type == "cpu" else None
    out: dict = {"methods": {}}
    for m in methods:
        model = models.get(m.name)
        reps = (cnn_repeats or repeats) if model is not None else repeats  # a CNN call can take seconds on a CPU
        stages, _ = time_synthesis(volume, tf, camera, reps, heuristic=m.heuristic, model=model,
                                   settings=settings, refine_steps=m.refine_steps, device=device,
                                   render_backend=backend, warp_out=buf, recast=m.recast,
                                   references=m.references, target_psnr=m.target_psnr,
                                   budget_ms=m.budget_ms)  # fmt: skip
        out["methods"][m.name] = stages
    full = median_ms(
        lambda: render(
            volume, tf, camera, views="all", heuristics=(), settings=settings, backend=backend, device=device
        ),
        max(1, repeats // 2),
        device,
    )
    out["full_render"] = full
    for t in out["methods"].values():
        t["full_render"] = full
        t["speedup"] = full / t["total"]
    return out


def time_methods(
    ds,
    methods: Sequence,
    models: Mapping,
    indices: Sequence[int],
    device: torch.device,
    repeats: int = 3,
    cnn_repeats: int | None = None,
    size: Sequence[int] | None = None,
    scenes: Callable | None = None,
    log=print,
) -> dict:
    """Table 1 for every method, averaged over the scenes of the samples ``indices`` of ``ds``.

    Args:
        ds: a :class:`lfnet.dataset.reader.LightFieldDataset` split.
        size: ``(height, width)`` to time at instead of the data set's image size.
        scenes: ``(manifest, item, cache) → (volume, tf, render_kwargs)`` (module docstring); ``None``: timing is
            reported unavailable.

    Returns:
        ``{"methods": {name: {stage: ms, total, full_render, speedup}}, "samples": [...], "settings": {...}}``
        (stage values are means over the samples of the per-sample medians); or ``{"unavailable": reason}``.
    """
    if scenes is None:
        return {"unavailable": "no scene builder (timing.scenes) to rebuild the data set's scenes"}
    cache: dict = {}
    per_sample = []
    try:
        for i in indices:
            item = ds.get(i, views=[0], heuristics=())
            volume, tf, kw = scenes(ds.manifest, item, cache)
            camera = item["camera"]
            if size is not None:
                camera = camera.with_(height=int(size[0]), width=int(size[1]))
            log(f"  timing {ds.split} #{i} ({item['volume_id']}, {item['tf_id']}, {camera.width}×{camera.height}) ...")
            backend = kw["backend"] if device.type == "cpu" else "auto"
            t = stage_times(
                volume.to(device),
                tf,
                camera,
                methods,
                models,
                kw["settings"],
                device,
                repeats,
                cnn_repeats,
                backend=backend,
            )
            per_sample.append(
                {
                    "split": ds.split,
                    "index": int(i),
                    "volume_id": item["volume_id"],
                    "tf_id": item["tf_id"],
                    "size": [camera.height, camera.width],
                    **t,
                }
            )
    except (FileNotFoundError, ImportError, KeyError) as exc:
        return {"unavailable": f"the data set's scenes cannot be rebuilt for timing ({type(exc).__name__}: {exc})"}
    keys = (*STAGE_KEYS, "full_render")
    mean = {
        m.name: {k: sum(s["methods"][m.name][k] for s in per_sample) / len(per_sample) for k in keys} for m in methods
    }
    for t in mean.values():
        t["speedup"] = t["full_render"] / t["total"]
    settings = {**kw["settings"].__dict__, "shading": kw["settings"].shading is not None}
    return {
        "methods": mean,
        "samples": per_sample,
        "repeats": int(repeats),
        "device": str(device),
        "settings": settings,
        "backend": backend,
        "grid": list(camera.grid),
    }
