"""The timing breakdown of the paper's Table 1 per method, next to ray-casting the full light field.

The scene of a data-set sample is rebuilt from its ids (the subject from the family's phantom or volume file, the
TF from its id, the stored camera, the generating render settings), so the times are those of the light fields
that were scored. All numbers of one call come from one run on one machine: medians over ``repeats`` calls after a
warm-up (:func:`lfnet.bench.median_ms`).

Stages (DESIGN §4): ``render_reference`` (the reference view, colour only), ``depth_heuristic`` (the extra cost of
tracking the heuristic in the same pass: ray-casting with it minus without it, ≥ 0), ``disparity`` (Z-buffer →
disparity, eqs. 1–3), ``warp`` (with the method's refinement), ``cnn`` (network + residual; 0 without one);
``total`` is their sum, ``full_render`` ray-casts every view with the same settings, ``speedup`` = full / total.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch

from lfnet.bench import median_ms
from lfnet.disparity import zbuffer_to_disparity
from lfnet.pipeline import TIMING_KEYS
from lfnet.render import render
from lfnet.warp import warp_light_field

__all__ = ["dataset_scene", "stage_times", "time_methods"]


def dataset_scene(manifest: Mapping, item: Mapping, cache: dict | None = None):
    """``(volume, tf, render_kwargs)`` of a data-set sample, rebuilt from the manifest's generating config.

    Raises:
        FileNotFoundError: when the sample's volume file is not where the config says.
    """
    from data_gen.generate import render_kwargs
    from data_gen.sampling import SubjectCache, make_tf

    cfg = manifest["config"]
    cache = {} if cache is None else cache
    if "subjects" not in cache:
        cache["subjects"] = SubjectCache(cfg[cfg["family"]], cfg["volumes"], capacity=4)
    volume = cache["subjects"].get(item["volume_id"])
    return volume, make_tf(item["tf_id"]), render_kwargs(cfg["render"])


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

    def ref(hs=()):
        return render(
            volume, tf, camera, views="reference", heuristics=hs, settings=settings, backend=backend, device=device
        )

    plain = median_ms(lambda: ref(), repeats, device)
    per_h: dict[str, dict] = {}
    per_warp: dict[tuple, float] = {}
    out: dict = {"methods": {}}
    buf = torch.empty(1, camera.n_views, 3, camera.height, camera.width) if device.type == "cpu" else None
    for m in methods:
        h = m.heuristic
        if h not in per_h:
            res = ref((h,))
            zb = res.depth[h][0]
            disp = zbuffer_to_disparity(zb, camera).float()
            per_h[h] = {
                "with": median_ms(lambda h=h: ref((h,)), repeats, device),
                "disparity": median_ms(lambda zb=zb: zbuffer_to_disparity(zb, camera), repeats, device),
                "rgb": res.rgb,
                "disp": disp[None],
            }
        p = per_h[h]
        if m.warp_key not in per_warp:
            per_warp[m.warp_key] = median_ms(
                lambda p=p, m=m: warp_light_field(
                    p["rgb"], p["disp"], camera.grid, camera.reference_index, refine_steps=m.refine_steps, out=buf
                ),
                repeats,
                device,
            )
        cnn = 0.0
        model = models.get(m.name)
        if model is not None:
            from lfnet.models import apply_residual

            warped = warp_light_field(
                p["rgb"], p["disp"], camera.grid, camera.reference_index, refine_steps=m.refine_steps
            )
            mdev = next((q.device for q in model.parameters()), device)
            w, d = warped.to(mdev), p["disp"].to(mdev)
            cnn = median_ms(lambda w=w, d=d, model=model: apply_residual(w, model(w, d)), cnn_repeats or repeats, mdev)
        stages = {
            "render_reference": plain,
            "depth_heuristic": max(0.0, p["with"] - plain),
            "disparity": p["disparity"],
            "warp": per_warp[m.warp_key],
            "cnn": cnn,
        }
        assert tuple(stages) == TIMING_KEYS
        out["methods"][m.name] = {**stages, "total": sum(stages.values())}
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
    log=print,
) -> dict:
    """Table 1 for every method, averaged over the scenes of the samples ``indices`` of ``ds``.

    Args:
        ds: a :class:`lfnet.dataset.LightFieldDataset` split.
        size: ``(height, width)`` to time at instead of the data set's image size.

    Returns:
        ``{"methods": {name: {stage: ms, total, full_render, speedup}}, "samples": [...], "settings": {...}}``
        (stage values are means over the samples of the per-sample medians); or ``{"unavailable": reason}``.
    """
    cache: dict = {}
    per_sample = []
    try:
        for i in indices:
            item = ds.get(i, views=[0], heuristics=())
            volume, tf, kw = dataset_scene(ds.manifest, item, cache)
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
    keys = (*TIMING_KEYS, "total", "full_render")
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
