"""Synthesis from several reference views (``references=N|auto`` with N > 1; DESIGN §6).

The N reference views (:mod:`lfnet.synthesis.references`) are ray-cast together in one pass, each with its depth
heuristic, the front (``first_hit``) for the reliability score's transparency term, and its layers when
``layers > 1``. Every reference is warped only to the target views that list it among their nearest references,
with the disparity it reads there as a fourth channel; each such read is scored by the reliability terms from that
reference (:func:`lfnet.synthesis.reliability.reliability_score`) and the candidates are blended per pixel
(:mod:`lfnet.synthesis.blend`). The reference views themselves are exact: their ray-cast colour.

Re-casting then ranks the *blended* score, so its budget goes to pixels that no reference sees; the CNN, when
given, runs on the blend as on a single warp. Stage times (:mod:`lfnet.synthesis.timing`): ``render_reference``
is all the casts; ``warp`` holds every reference's warp, the scores of its reads and the blend (split in
``references["ms"]``).
"""

from __future__ import annotations

import time
from dataclasses import replace

import torch

from lfnet.render import RenderSettings, render
from lfnet.render.layers import grid_reach
from lfnet.synthesis.blend import CandidateTable, blend_candidates
from lfnet.synthesis.disparity import eye_to_disparity, zbuffer_to_disparity
from lfnet.synthesis.layered_warp import layer_disparities, warp_layers
from lfnet.synthesis.predicted_error import predict_references
from lfnet.synthesis.recast import cast_pixels, select_pixels
from lfnet.synthesis.references import ReferencePlan, nearest_references
from lfnet.synthesis.reliability import ReliabilitySettings, reliability_score
from lfnet.synthesis.residual import add_residual
from lfnet.synthesis.result import FRONT_HEURISTIC, SynthesisResult
from lfnet.synthesis.settings import SynthesisSettings
from lfnet.synthesis.warp import warp_light_field

__all__ = ["synthesise_references"]


def synthesise_references(volume, tf, camera, s: SynthesisSettings, plan: ReferencePlan, *, model, device, timer,
                          path: str, split_timing: bool):  # fmt: skip
    """The light field of ``camera`` from the references of ``plan`` (module docstring); returns a
    :class:`lfnet.synthesis.result.SynthesisResult`."""
    views = list(plan.views)
    cols = camera.grid[1]
    V, H, W = camera.n_views, camera.height, camera.width
    layering = s.layer_settings()
    tracked = (s.heuristic,) if s.heuristic == FRONT_HEURISTIC else (s.heuristic, FRONT_HEURISTIC)

    def cast(heuristics, split=None):
        eye = path == "linear" and bool(heuristics)
        return render(volume, tf, camera, views=views, heuristics=heuristics, settings=s.render,
                      backend=s.render_backend, device=device, return_eye_depth=eye, layers=split)  # fmt: skip

    colour_only = (lambda: cast(())) if split_timing else None
    if layering is None:
        ref = timer.reference_cast(lambda: cast(tracked), colour_only)
    else:
        heuristic_only = (lambda: cast(tracked)) if split_timing else None
        ref = timer.reference_cast(lambda: cast(tracked, layering), colour_only, heuristic_only)

    with timer("disparity"):
        disp, fronts, spans = [], [], []
        for k in range(len(views)):
            if path == "linear":
                d = eye_to_disparity(ref.eye_depth[s.heuristic][k].to(torch.float32), camera)
            else:
                d = zbuffer_to_disparity(ref.depth[s.heuristic][k], camera)
            d = d.to(torch.float32)
            disp.append(d)
            front = zbuffer_to_disparity(ref.depth[FRONT_HEURISTIC][k], camera).to(torch.float32)
            if layering is not None:  # what the layers leave misplaced: their largest in-layer span
                ld, span = layer_disparities(ref.layers.view(k), d, camera)
                spans.append((ld, span))
                front = d + (span[:, 1] - span[:, 0]).amax(dim=0, keepdim=True)
            fronts.append(front)

    # the blend's reliable / unreliable split (score < 1) needs the calibrated splat, whatever ranks a budget: the
    # gather score calls reads that no surface lands on between two plates reliable (tests/test_references.py)
    blend_terms = replace(s.reliability or ReliabilitySettings(), method="splat")
    pairs = nearest_references(camera.grid, tuple(views))
    table = CandidateTable(pairs, tuple(views), cols)
    ms = {"warp": 0.0, "score": 0.0, "blend": 0.0}
    with timer("warp"):
        cand = torch.empty(len(table), 4, H, W, dtype=torch.float32)
        score = torch.empty(len(table), H, W, dtype=torch.float32)
        for k, view in enumerate(views):
            targets, sl = table.targets(k)
            if not targets:
                continue
            rgb = ref.rgb[k].to("cpu", torch.float32)
            d = disp[k].cpu()
            ref_index = (view // cols, view % cols)
            t0 = time.perf_counter()
            if layering is None:
                rgbd = torch.empty(1, 4, H, W)
                rgbd.numpy()[0, :3], rgbd.numpy()[0, 3] = rgb.numpy(), d.numpy()[0]  # numpy: no thread-pool wake
                warp_light_field(rgbd, d[None], grid=camera.grid, ref_index=ref_index,
                                 refine_steps=s.refine_steps, backend=s.warp_backend, out=cand[sl][None],
                                 views=targets)  # fmt: skip
            else:
                ld, span = spans[k]
                bg = (s.render or RenderSettings()).background
                merge = layering.merge_px / max(grid_reach(camera), 1e-12)
                lf = warp_layers(ref.layers.view(k), ld, camera.grid, ref_index, s.refine_steps, bg,
                                 method=layering.warp, span=span, merge=merge, backend=s.warp_backend)  # fmt: skip
                cand[sl, :3] = lf[targets].cpu()
                cand[sl, 3:] = warp_light_field(d[None], d[None], grid=camera.grid, ref_index=ref_index,
                                                refine_steps=s.refine_steps, views=targets)[0]  # fmt: skip
            t1 = time.perf_counter()
            score[sl] = reliability_score(d, camera.grid, fronts[k], ref.alpha[k], blend_terms, rgb,
                                          ref_index=ref_index, views=targets)  # fmt: skip
            ms["warp"] += 1e3 * (t1 - t0)
            ms["score"] += 1e3 * (time.perf_counter() - t1)
        t0 = time.perf_counter()
        warped = torch.empty(V, 3, H, W, dtype=torch.float32)
        blended = torch.zeros(V, H, W, dtype=torch.float32)
        blend_candidates(cand, score, table, warped, blended)
        for k, view in enumerate(views):  # the reference views are exact
            warped[view] = ref.rgb[k].cpu()
        ms["blend"] = 1e3 * (time.perf_counter() - t0)
    warped = warped.to(device)

    flat, exact, cost = torch.empty(0, dtype=torch.int64), None, {}
    if s.recast:
        with timer("recast"):
            if s.mask is not None:
                raise ValueError("a learned mask ranks the warp of one reference; use references=1 with it")
            t0 = time.perf_counter()
            flat = select_pixels(blended, s.recast, views)
            cost = {"score_ms": 0.0, "select_ms": 1e3 * (time.perf_counter() - t0)}  # the score is the blend's
            exact = cast_pixels(volume, tf, camera, flat, warped, cost, settings=s.render, backend=s.render_backend,
                                device=device)  # fmt: skip
    predicted = None
    if s.predict:
        refs = [(view, ref.rgb[k], disp[k], fronts[k], ref.alpha[k]) for k, view in enumerate(views)]
        predicted = predict_references(refs, camera.grid, pairs, recast_pixels=flat, reliability=s.reliability)
    centre = min(range(len(views)), key=lambda k: _distance(views[k], camera.reference_view, cols))
    out = warped
    if model is not None:
        with timer("cnn"):
            out = add_residual(model, warped, disp[centre], device, flat, exact)
            for k, view in enumerate(views):
                out[view] = ref.rgb[k]
    n_free = (V - len(views)) * H * W
    return SynthesisResult(
        predicted=predicted,
        lightfield=out,
        disparity=disp[centre],
        reference=ref.rgb[centre],
        zbuffer=ref.depth[s.heuristic][centre],
        warped=warped,
        timings=timer.stages(),
        depth_path=path,
        recast_pixels=flat,
        recast_fraction=flat.numel() / max(1, n_free),
        reference_casts=list(timer.casts),
        layers=ref.layers,
        layer_disparity=spans[centre][0] if spans else None,
        reference_render=ref,
        references={**plan.to_dict(), "ms": ms},
        reference_views=plan.views,
        blend_score=blended,
        recast_cost=cost,
        camera=camera,
        tf=tf,
        volume=volume,
    )


def _distance(a: int, b: int, cols: int) -> float:
    return float(((a // cols - b // cols) ** 2 + (a % cols - b % cols) ** 2) ** 0.5)
