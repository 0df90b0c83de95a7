"""The planner: the light field that meets a quality target fastest, or the best one within a time budget
(``target_psnr=P`` / ``budget_ms=T``, DESIGN §7), and ``layers=auto``.

**The probe.** One cast of the centre reference at a quarter of the resolution (as ``references=auto`` does), with
the depth heuristic, the front (``first_hit``) and up to four depth layers. Its time gives this machine's cost of a
ray on this volume, and a warp of the probe to every view the cost of a warped pixel.

**``layers=auto``.** From the probe's layers: the share of the rays' visible colour (each layer's opacity times
the transmittance in front of it) held by layers at least a quarter of a pixel of disparity (at the grid's largest
offset, in probe pixels: a full-resolution pixel) behind the first. ``K`` is one plus the number of layer slots
behind the first that hold at least :data:`LAYER_SHARE` of it: 1 on an opaque surface, more where colour lies
behind it.

**The candidates.** references × layers × re-cast budget (:data:`PLAN_REFERENCES`, ``1`` and ``layers=auto``'s K,
:data:`PLAN_RECAST`). For each, the predicted error (:mod:`lfnet.synthesis.predicted_error`) from the probe: each
view is predicted as the centre reference's view at the view's offset from *its* nearest reference of that
candidate (the probe sees the scene from the centre only), re-casting removes the largest raw errors, and the
calibration's ``probe_*`` scales map the probe's errors to the full-resolution light field's. The predicted time
is a cost model of the stages: ``c_ray`` and ``c_warp`` measured by the probe, times the candidate's rays and
warped pixels, with shape constants fitted offline (``calibration.json["cost"]``).

**The choice.** ``target_psnr``: the fastest candidate predicted to reach it (none: the best predicted, and a
warning that says so). ``budget_ms``: the best predicted within it (none: the fastest, and a warning). The plan,
its candidates and why: ``SynthesisResult.plan`` (``timings.json["plan"]``).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
import torch

from lfnet.render import LayerSettings, render
from lfnet.render.layers import grid_reach
from lfnet.synthesis.disparity import zbuffer_to_disparity
from lfnet.synthesis.layered_warp import layer_disparities
from lfnet.synthesis.predicted_error import (
    ErrorCalibration,
    load_calibration,
    predicted_pixels,
    psnr_of,
    view_mse,
)
from lfnet.synthesis.references import nearest_references, place_references
from lfnet.synthesis.result import FRONT_HEURISTIC
from lfnet.synthesis.settings import parse_target
from lfnet.synthesis.warp import warp_light_field

__all__ = [
    "COST_DEFAULTS",
    "LAYER_SHARE",
    "PLAN_RECAST",
    "PLAN_REFERENCES",
    "PROBE_FACTOR",
    "PROBE_LAYERS",
    "Probe",
    "auto_layer_count",
    "candidate_settings",
    "cost_terms",
    "plan_synthesis",
    "predict_ms",
    "probe_features",
    "probe_raw",
    "probe_scene",
]

#: the reference counts the planner weighs (those that tile the grid and leave most views to warp)
PLAN_REFERENCES = (1, 2, 4, 6, 9)
#: the re-cast budgets it weighs (fractions of the non-reference pixels)
PLAN_RECAST = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2)
#: ``layers=auto``: a layer slot counts when it holds this share of the visible colour
LAYER_SHARE = 0.05
#: the probe's resolution divisor
PROBE_FACTOR = 4
#: the most layers the probe splits a ray into
PROBE_LAYERS = 4


@dataclass
class Probe:
    """What the planner measured: the quarter-resolution cast and this machine's costs.

    Attributes:
        camera: the probe's camera; colour, disparity, front, alpha: its reference maps (``[C, h, w]``,
            disparities in probe pixels); layer_front: the front with layers (disparity plus the layers' span).
        layers: ``layers=auto``'s K and the shares it counted; ray_ms: ms per probe ray of the cast;
            warp_ms: ms per warped probe pixel (one view); ms: the probe's whole time.
    """

    camera: object
    colour: torch.Tensor
    disparity: torch.Tensor
    front: torch.Tensor
    layer_front: torch.Tensor
    alpha: torch.Tensor
    layers: int
    shares: list
    ray_ms: float
    warp_ms: float
    ms: float


def auto_layer_count(layers, disparity: torch.Tensor, camera, tolerance_px: float = 1.0 / PROBE_FACTOR):
    """``layers=auto``'s K (module docstring) from a reference cast's :class:`lfnet.render.Layers` (one view) and
    its single-depth disparity; ``tolerance_px`` in the cast's pixels. Returns ``(K, shares per slot)``."""
    a = layers.alpha[0, :, 0].to("cpu", torch.float32).numpy()  # [K, h, w]
    trans = np.cumprod(np.concatenate([np.ones_like(a[:1]), 1.0 - a[:-1]]), axis=0)
    weight = trans * a
    ld, _ = layer_disparities(layers, disparity, camera)
    ld = ld[:, 0].cpu().numpy()
    behind = np.abs(ld - ld[:1]) * grid_reach(camera) > tolerance_px
    total = max(float(weight.sum()), 1e-12)
    shares = [float((weight[k] * behind[k]).sum() / total) for k in range(a.shape[0])]
    return 1 + sum(1 for s in shares[1:] if s >= LAYER_SHARE), shares


def probe_scene(volume, tf, camera, s, device) -> Probe:
    """Cast the probe (module docstring) and time it and a warp of it."""
    t0 = time.perf_counter()
    probe = camera.with_(width=max(16, camera.width // PROBE_FACTOR), height=max(16, camera.height // PROBE_FACTOR))
    tracked = (s.heuristic,) if s.heuristic == FRONT_HEURISTIC else (s.heuristic, FRONT_HEURISTIC)
    split = LayerSettings(max_layers=PROBE_LAYERS, tolerance_px=1.0 / PROBE_FACTOR)
    t1 = time.perf_counter()
    cast = render(volume, tf, probe, views="reference", heuristics=tracked, settings=s.render,
                  backend=s.render_backend, device=device, layers=split)  # fmt: skip
    cast_ms = 1e3 * (time.perf_counter() - t1)
    d = zbuffer_to_disparity(cast.depth[s.heuristic][0], probe).to("cpu", torch.float32)
    front = zbuffer_to_disparity(cast.depth[FRONT_HEURISTIC][0], probe).to("cpu", torch.float32)
    layers = cast.layers.to("cpu")
    k, shares = auto_layer_count(layers, d, probe)
    _, span = layer_disparities(layers, d, probe)
    layer_front = d + (span[:, 1] - span[:, 0]).amax(dim=0, keepdim=True)
    rgb = cast.rgb[0].to("cpu", torch.float32)
    t2 = time.perf_counter()
    warp_light_field(rgb[None], d[None], grid=probe.grid, ref_index=probe.reference_index, backend=s.warp_backend)
    warp_ms = 1e3 * (time.perf_counter() - t2) / (probe.n_views * probe.width * probe.height)
    rays = probe.width * probe.height
    return Probe(probe, rgb, d, front, layer_front, cast.alpha[0].to("cpu", torch.float32), k, shares,
                 cast_ms / rays, warp_ms, 1e3 * (time.perf_counter() - t0))  # fmt: skip


def _virtual_views(grid: tuple[int, int], views: tuple[int, ...]) -> np.ndarray:
    """``[V]``: for each view, the centre reference's view at the same offset as the view from its nearest
    reference (clamped to the grid); the references map to the centre itself."""
    rows, cols = grid
    near = nearest_references(grid, views)
    out = np.empty(rows * cols, np.int64)
    for v in range(rows * cols):
        r = views[near[v][0][0]]
        row = min(max(rows // 2 + v // cols - r // cols, 0), rows - 1)
        col = min(max(cols // 2 + v % cols - r % cols, 0), cols - 1)
        out[v] = row * cols + col
    return out


def probe_raw(probe: Probe, layered: bool, s, cal: ErrorCalibration) -> np.ndarray:
    """``[V, h, w]``: the raw error of every view warped from the probe (with the layers' front when ``layered``)."""
    front = probe.layer_front if layered else probe.front
    return predicted_pixels(probe.colour, probe.disparity, front, probe.alpha, probe.camera.grid,
                            reliability=s.reliability, cap_px=cal.cap_px)  # fmt: skip


def probe_features(raw: np.ndarray, views: tuple[int, ...], grid, recasts) -> tuple[np.ndarray, dict]:
    """The probe's view of one references × layers choice: ``(free views, {budget: (total, remaining, share)})``
    per view (the raw error's mean before and after the budget, and the share of pixels it re-casts); a budget
    takes the largest raw errors of the non-reference views (one sort for all budgets)."""
    V = grid[0] * grid[1]
    per_view = raw[_virtual_views(grid, views)].reshape(V, -1)  # [V, n]
    free = np.setdiff1d(np.arange(V), views)
    n = per_view.shape[1]
    total = per_view.mean(axis=1).astype(np.float64)
    vals = per_view[free].ravel()
    nz = np.flatnonzero(vals > 0)  # most reads are in place: only the others need an order
    order = nz[np.argsort(vals[nz])[::-1]]
    owner = order // n  # slot in ``free`` of each value, largest value first
    out = {}
    for f in recasts:
        remaining, share = total.copy(), np.zeros(V)
        k = int(round(f * vals.size))
        if k:
            top = order[:k]
            removed = np.bincount(owner[:k], weights=vals[top], minlength=len(free))
            spare = (k - len(top)) / vals.size  # a budget beyond the misplaced reads: error-free reads, spread evenly
            share[free] = np.bincount(owner[:k], minlength=len(free)) / n + spare
            remaining[free] = np.maximum(total[free] - removed / n, 0.0)
        out[f] = (total, remaining, share)
    return free, out


def _predict_recasts(raw, views, grid, recasts, family: str, cal: ErrorCalibration) -> dict:
    """Predicted mean PSNR (non-reference views) of one references × layers choice at each budget."""
    free, feats = probe_features(raw, views, grid, recasts)
    out = {}
    for f, (total, remaining, share) in feats.items():
        mse = view_mse(total, remaining, share, "probe_" + family, cal)
        out[f] = float(np.mean([psnr_of(float(mse[v])) for v in free]))
    return out


#: the cost model's terms (ms = Σ coefficient · term) and the coefficients used before a calibration has any
COST_DEFAULTS = {"fixed": 5.0, "cast": 1.0, "cast_layer": 0.5, "warp": 1.0, "warp_layer": 1.0, "warp_refs": 2.0,
                 "score": 1.0, "recast": 2.0}  # fmt: skip


def cost_terms(ray_ms: float, warp_ms: float, camera, refs: int, layers: int, recast: float) -> dict:
    """The cost model's terms of a candidate: the probe's ms per ray and per warped pixel times the candidate's
    reference rays (and their layers), warped pixels (per layer, with a blend of several references), scored
    pixels and re-cast rays."""
    px = camera.width * camera.height
    V = camera.n_views
    cast, warp = ray_ms * refs * px, warp_ms * V * px
    return {"fixed": 1.0, "cast": cast, "cast_layer": cast * (layers - 1), "warp": warp,
            "warp_layer": warp * (layers - 1), "warp_refs": warp * (refs > 1), "score": warp * (recast > 0),
            "recast": ray_ms * recast * (V - refs) * px}  # fmt: skip


def predict_ms(probe: Probe, camera, refs: int, layers: int, recast: float, cost: dict) -> float:
    """The cost model (module docstring): ms of the candidate's synthesis stages on this machine."""
    terms = cost_terms(probe.ray_ms, probe.warp_ms, camera, refs, layers, recast)
    return float(sum(cost.get(k, COST_DEFAULTS[k]) * v for k, v in terms.items()))


def candidate_settings(grid: tuple[int, int], auto_layers: int, fixed: dict | None = None) -> list[dict]:
    """The candidates for ``grid`` (module docstring); ``fixed`` pins options the user gave."""
    fixed = fixed or {}
    V = grid[0] * grid[1]
    refs = []
    for n in PLAN_REFERENCES:
        if n <= max(1, V // 4):
            try:
                refs.append((n, place_references(grid, n).views))
            except ValueError:
                continue
    layer_options = sorted({1, auto_layers})
    out = []
    for n, views in refs:
        if "references" in fixed and fixed["references"] != n:
            continue
        for k in layer_options:
            if "layers" in fixed and fixed["layers"] != k:
                continue
            for f in PLAN_RECAST:
                if "recast" in fixed and fixed["recast"] != f:
                    continue
                out.append({"references": n, "views": views, "layers": k, "recast": f})
    return out


def plan_synthesis(volume, tf, camera, s, device, calibration: ErrorCalibration | None = None,
                   offset_db: float = 0.0, reserve_ms: float = 0.0):  # fmt: skip
    """Plan one synthesis for ``s.target_psnr`` or ``s.budget_ms``: ``(settings to run, plan dict)``;
    ``offset_db`` shifts every candidate's predicted PSNR (what a check of this scene measured against the
    prediction, :mod:`lfnet.synthesis.plan_rounds`); ``reserve_ms`` of a budget is kept for the check."""
    cal = calibration or load_calibration()
    target = parse_target(s.target_psnr, s.budget_ms)
    probe = probe_scene(volume, tf, camera, s, device)
    fixed = {}
    if s.references != 1 and s.references != "auto":
        fixed["references"] = s.references
    if s.layers != "auto" and s.layers != 1:
        fixed["layers"] = s.layers
    if s.recast not in (0.0, "auto"):
        fixed["recast"] = s.recast
    cands = candidate_settings(camera.grid, probe.layers, fixed)
    if not cands:  # the user's pins leave nothing the planner weighs: plan over them as given
        cands = candidate_settings(camera.grid, probe.layers)
    t0 = time.perf_counter()
    raws = {k: probe_raw(probe, k > 1, s, cal) for k in {c["layers"] for c in cands}}
    cost = cal.fit.get("cost", {})
    rows, psnrs = [], {}
    for c in cands:
        key = (c["references"], c["layers"])
        if key not in psnrs:
            family = "references" if c["references"] > 1 else ("layers" if c["layers"] > 1 else "single")
            budgets = sorted({d["recast"] for d in cands if (d["references"], d["layers"]) == key})
            psnrs[key] = _predict_recasts(raws[c["layers"]], c["views"], camera.grid, budgets, family, cal)
        ms = predict_ms(probe, camera, c["references"], c["layers"], c["recast"], cost)
        rows.append({"references": c["references"], "layers": c["layers"], "recast": c["recast"],
                     "predicted_ms": ms, "predicted_psnr": psnrs[key][c["recast"]] + offset_db})  # fmt: skip
    kind, value = target
    warn = None
    if kind == "psnr":
        ok = [r for r in rows if r["predicted_psnr"] >= value]
        if ok:
            chosen = min(ok, key=lambda r: (r["predicted_ms"], -r["predicted_psnr"]))
            why = f"the fastest of {len(ok)} candidates predicted to reach {value:g} dB"
        else:
            chosen = max(rows, key=lambda r: (r["predicted_psnr"], -r["predicted_ms"]))
            warn = (f"no candidate is predicted to reach {value:g} dB; chose the best predicted, "
                    f"{chosen['predicted_psnr']:.1f} dB")  # fmt: skip
            why = warn
    else:
        ok = [r for r in rows if r["predicted_ms"] + reserve_ms <= value]
        if ok:
            chosen = max(ok, key=lambda r: (r["predicted_psnr"], -r["predicted_ms"]))
            why = f"the best predicted of {len(ok)} candidates predicted within {value:g} ms"
        else:
            chosen = min(rows, key=lambda r: r["predicted_ms"])
            warn = (f"no candidate is predicted to fit {value:g} ms; chose the fastest, predicted "
                    f"{chosen['predicted_ms']:.0f} ms")  # fmt: skip
            why = warn
    if warn:
        warnings.warn(warn, stacklevel=3)
    plan = {
        "target": {"psnr": value} if kind == "psnr" else {"budget_ms": value},
        "candidates": rows,
        "chosen": dict(chosen),
        "why": why,
        "warnings": [warn] if warn else [],
        "probe": {
            "ms": probe.ms,
            "predict_ms": 1e3 * (time.perf_counter() - t0),
            "ray_ms": probe.ray_ms,
            "warp_ms": probe.warp_ms,
            "auto_layers": probe.layers,
            "layer_shares": probe.shares,
            "size": [probe.camera.width, probe.camera.height],
        },
        "calibration": cal.name,
        "reserve_ms": reserve_ms,
    }
    settings = s.replace(references=chosen["references"], layers=chosen["layers"], recast=chosen["recast"],
                         target_psnr=None, budget_ms=None)  # fmt: skip
    return settings, plan
