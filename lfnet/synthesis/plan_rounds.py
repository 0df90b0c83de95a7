"""The planner checks its pick: plan, synthesise, check (:mod:`lfnet.synthesis.check`), and re-cast more where the
check falls short of the target (DESIGN §8, ``timings.json["plan"]["rounds"]``).

``target_psnr=P``: after the planner's pick is synthesised and checked, a check short of ``P`` starts another round:
the re-cast budget grows by the share of pixels that the check's samples say hold the missing error (the drawn
pixels ranked by the proposal's weight, :func:`extra_recast`), and the light field is synthesised again with the
larger budget (the re-cast pixels ranked by the reliability score, reusing the reference cast where one reference
allows it) and checked again, at most :data:`MAX_ROUNDS` rounds. A check more than :data:`SURPLUS_DB` above ``P`` is
said in ``plan["why"]``; both teach the planner this scene (:func:`scene_offset`): the next plan of the same scene
and settings shifts every candidate's predicted PSNR by what the check measured against the prediction, so it may
pick cheaper (or dearer). ``plan["reached"]`` says whether the last check reached ``P``; short of it, a warning.

``budget_ms=T``: the check's own time counts inside the budget: the planner keeps the check's expected time
(:func:`check_ms_guess`) out of ``T`` (``plan["reserve_ms"]``), and the one round records what the check measured.
"""

from __future__ import annotations

import json
import time
import warnings

import numpy as np

__all__ = ["MAX_ROUNDS", "SURPLUS_DB", "check_ms_guess", "checked_plan", "extra_recast", "scene_key", "scene_offset"]

#: the most rounds (the first included) a target may take
MAX_ROUNDS = 3
#: aim this far above the target when sizing another round's re-cast (the check's spread)
MARGIN_DB = 0.3
#: a check this far above the target is "well above" (said in ``plan["why"]``)
SURPLUS_DB = 2.0
#: the planner's memory of checked scenes: scene key → (measured − predicted dB, the check's ms)
_MEMORY: dict = {}
_MEMORY_SIZE = 64


def scene_key(volume, tf, camera, s) -> str:
    """What makes two plans the same scene and settings: the volume and TF objects, the camera and the options
    the planner does not choose."""
    fixed = {k: str(getattr(s, k)) for k in ("heuristic", "render", "reliability", "refine_steps", "depth_path")}
    return json.dumps([id(volume), id(tf), getattr(tf, "name", ""), camera.to_dict(), fixed], sort_keys=True,
                      default=str)  # fmt: skip


def scene_offset(key: str) -> float:
    """What the last check of this scene measured against the planner's prediction (dB; 0 for a new scene)."""
    return _MEMORY.get(key, (0.0, None))[0]


def check_ms_guess(key: str, budget_ms: float) -> float:
    """The check's expected time: what it took on this scene last time, else a tenth of the budget."""
    last = _MEMORY.get(key, (0.0, None))[1]
    return float(last) if last is not None else 0.1 * budget_ms


def _remember(key: str, offset: float, check_ms: float) -> None:
    if len(_MEMORY) >= _MEMORY_SIZE and key not in _MEMORY:
        _MEMORY.pop(next(iter(_MEMORY)))
    _MEMORY[key] = (float(offset), float(check_ms))


def extra_recast(check, camera, deficit_db: float, free_pixels: int) -> float:
    """The share of the non-reference pixels to re-cast besides those already re-cast, so that the check's mean
    PSNR gains ``deficit_db``: every view must lose ``1 − 10^(−deficit/10)`` of its error; the check's samples,
    ranked by the proposal's weight, say how many pixels hold that share of the error (Horvitz–Thompson sums
    of the error and of the pixel count above each weight)."""
    need = 1.0 - 10.0 ** (-max(deficit_db, 0.0) / 10.0)
    if check is None or check.err is None or not check.err.size:
        return 0.05
    N = float(camera.height * camera.width)
    err_w = check.err / (N * check.q)  # each draw's share of its view's MSE, times n_v
    count_w = 1.0 / check.q  # each draw's pixels, times n_v
    view = check.flat // int(N)
    n_v = np.bincount(view, minlength=camera.n_views).astype(np.float64)
    scale = 1.0 / n_v[view]
    order = np.argsort(-check.weight)
    err_cum = np.cumsum((err_w * scale)[order])
    if err_cum[-1] <= 0:
        return 0.0
    k = int(np.searchsorted(err_cum, need * err_cum[-1]))
    pixels = float(np.sum((count_w * scale)[order[: k + 1]]))
    return float(min(1.0, 1.25 * pixels / max(free_pixels, 1)))


def _round(res, ms: float) -> dict:
    c = res.check.to_dict() if res.check is not None else None
    if c is not None:
        c = {k: v for k, v in c.items() if not k.startswith("per_view")}
    s = res.settings
    return {"references": s.references, "layers": s.layers, "recast": res.recast_fraction, "check": c, "ms": ms}


def checked_plan(synthesise, plan_synthesis, volume, tf, camera, s, device, **call):
    """``target_psnr`` / ``budget_ms``: plan, synthesise, check, and for a target re-cast more until the check
    reaches it (module docstring). ``synthesise`` and ``plan_synthesis`` are the pipeline's and the planner's
    (passed in: this module sits beside them); ``call`` the synthesis' other arguments. Returns the last
    round's :class:`lfnet.synthesis.result.SynthesisResult` with ``plan`` (``rounds``, ``reached``)."""
    from lfnet.synthesis.check import DEFAULT_CHECK_RAYS
    from lfnet.synthesis.result import FRONT_HEURISTIC

    t0 = time.perf_counter()
    key = scene_key(volume, tf, camera, s)
    offset = scene_offset(key)
    check_rays = s.check_rays or DEFAULT_CHECK_RAYS  # a plan always checks its pick
    reserve = check_ms_guess(key, s.budget_ms) if s.budget_ms is not None else 0.0
    chosen, plan = plan_synthesis(volume, tf, camera, s, device, offset_db=offset, reserve_ms=reserve)
    probe_ms = 1e3 * (time.perf_counter() - t0)
    chosen = chosen.replace(check_rays=check_rays)
    rounds, res = [], None
    target = s.target_psnr
    for i in range(MAX_ROUNDS if target is not None else 1):
        t1 = time.perf_counter()
        reuse = {}
        cast = None if res is None else res.reference_render
        if cast is not None and len(res.reference_views) == 1 and FRONT_HEURISTIC in cast.depth:
            reuse = {"reference": cast}  # re-casting needs the front; a cast without it is cast again
        res = synthesise(volume, tf, camera, settings=chosen, device=device, **reuse, **call)
        rounds.append(_round(res, 1e3 * (time.perf_counter() - t1)))
        if target is None or res.check.psnr is None or res.check.psnr >= target or i == MAX_ROUNDS - 1:
            break
        V, H, W = camera.n_views, camera.height, camera.width
        free = (V - len(res.reference_views)) * H * W
        more = extra_recast(res.check, camera, target + MARGIN_DB - res.check.psnr, free)
        recast = min(1.0, res.recast_fraction + max(more, 0.005))
        chosen = chosen.replace(recast=recast)
    c = res.check
    measured = c.psnr if c is not None and c.psnr is not None else None
    predicted = plan["chosen"]["predicted_psnr"]
    if measured is not None and len(rounds) == 1:  # what this scene's prediction misses, for the next plan
        _remember(key, offset + measured - predicted, c.ms)
    elif c is not None:
        _remember(key, offset, c.ms)
    plan["rounds"] = rounds
    plan["offset_db"] = offset
    plan["ms"] = 1e3 * (time.perf_counter() - t0)
    plan["probe_ms"] = probe_ms
    if target is not None:
        reached = measured is None or measured >= target  # no warped pixel: exact
        plan["reached"] = reached
        if not reached:
            warn = (f"the planner's light field is checked at {measured:.1f} dB after {len(rounds)} rounds, short of "
                    f"the {target:g} dB target")  # fmt: skip
            plan["warnings"] = [*plan.get("warnings", []), warn]
            plan["why"] += f"; {warn}"
            warnings.warn(warn, stacklevel=3)
        elif measured is not None and measured - target > SURPLUS_DB:
            plan["why"] += (f"; checked at {measured:.1f} dB, {measured - target:.1f} dB above the target: the next "
                            f"call with this scene may pick cheaper")  # fmt: skip
        elif len(rounds) > 1:
            plan["why"] += f"; reached after {len(rounds)} rounds of re-casting (checked at {measured:.1f} dB)"
    res.plan = plan
    return res, probe_ms
