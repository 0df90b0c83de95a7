"""The speed/accuracy sweep's points and the choice among them (:mod:`lfnet.evaluation.sweep` measures them).

:func:`expand_points` turns the sweep's config into points: the base configuration, one-at-a-time variations along
:data:`AXES`, ``extra`` deltas, ``raycast`` steps, ``oracle`` re-cast budgets and the planner's picks.
:func:`pareto_front`: the measured points not dominated in (lower time, higher PSNR). :func:`recommend`: among the
synthesis points, the fastest one within ``rule_db`` dB of the best synthesis PSNR.
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["AXES", "expand_points", "pareto_front", "recommend"]

#: the configuration keys a sweep varies (one at a time, or together in ``extra``)
AXES = (
    "step_voxels",
    "early_termination",
    "empty_space_skipping",
    "heuristic",
    "refine_steps",
    "cnn",
    "dtype",
    "size",
    "backend",
    "recast",
    "layers",
    "baseline",
    "references",
)


#: axis → the short human label of one of its values (other axes: the value itself)
_LABELS = {
    "step_voxels": lambda v: f"step {v:g} vox",
    "early_termination": lambda v: f"ET {'off' if v is None else v}",
    "empty_space_skipping": lambda v: f"ESS {'on' if v else 'off'}",
    "refine_steps": lambda v: f"refine {v}",
    "cnn": lambda v: f"CNN {v}",
    "size": lambda v: f"{v}²",
    "backend": lambda v: f"{v} backend",
    "recast": lambda v: "re-cast auto" if v == "auto" else f"re-cast {100 * float(v):g} %",
    "layers": lambda v: f"{v} layers",
    "references": lambda v: f"{v} references",
    "baseline": lambda v: f"baseline {v:g}×",
}


def _label(axis: str, value) -> str:
    """A short human label of one axis value."""
    return _LABELS.get(axis, str)(value)


def expand_points(cfg: Mapping) -> list[dict]:
    """The sweep's points: the base, one-at-a-time variations (``axes``), ``extra`` deltas, ``raycast`` steps.

    Every point is ``{"family": "synthesis"|"raycast", "label", "axis", **the full configuration}``; values equal
    to the base's are skipped.

    >>> pts = expand_points({"base": {"step_voxels": 0.5, "heuristic": "two_layer"}, "axes": {"step_voxels": [0.5, 1]}})
    >>> [p["label"] for p in pts]
    ['base', 'step 1 vox']
    """
    base = {
        "step_voxels": 0.5,
        "early_termination": 0.99,
        "empty_space_skipping": True,
        "heuristic": "two_layer",
        "refine_steps": 0,
        "cnn": "none",
        "dtype": "float32",
        "size": 64,
        "backend": "auto",
        "recast": 0,
        "layers": 1,
        "baseline": 1.0,
        "references": 1,
        **dict(cfg.get("base") or {}),
    }
    points = [{"family": "synthesis", "label": "base", "axis": "base", **base}]
    for axis, values in dict(cfg.get("axes") or {}).items():
        if axis not in AXES:
            raise ValueError(f"unknown sweep axis {axis!r}; known: {', '.join(AXES)}")
        for v in values:
            if v != base[axis]:
                points.append({"family": "synthesis", "label": _label(axis, v), "axis": axis, **base, axis: v})
    for delta in cfg.get("extra") or []:
        delta = dict(delta)
        bad = set(delta) - set(AXES)
        if bad:
            raise ValueError(f"unknown keys {sorted(bad)} in sweep.extra; known: {', '.join(AXES)}")
        label = ", ".join(_label(k, v) for k, v in delta.items())
        points.append({"family": "synthesis", "label": label, "axis": "extra", **base, **delta})
    for sv in (cfg.get("raycast") or {}).get("step_voxels", []):
        points.append(
            {
                "family": "raycast",
                "label": f"ray-cast all, step {sv:g} vox",
                "axis": "raycast",
                **base,
                "step_voxels": sv,
                "heuristic": None,
                "refine_steps": None,
                "cnn": None,
            }
        )
    for budget in cfg.get("oracle") or []:  # re-cast the pixels with the largest true error: the best any mask does
        points.append({"family": "oracle", "label": f"oracle re-cast {100 * float(budget):g} %", "axis": "oracle",
                       **base, "recast": float(budget)})  # fmt: skip
    plan = dict(cfg.get("planner") or {})  # the planner's picks (lfnet.synthesis.planner), marked on the figure
    for t in plan.get("budgets_ms") or []:
        points.append({"family": "plan", "label": f"plan {float(t):g} ms", "axis": "plan", **base,
                       "budget_ms": float(t)})  # fmt: skip
    for t in plan.get("targets_db") or []:
        points.append({"family": "plan", "label": f"plan {float(t):g} dB", "axis": "plan", **base,
                       "target_psnr": float(t)})  # fmt: skip
    for p in points:  # scores at another image size or baseline are against another exact light field
        p["comparable"] = p["size"] == base["size"] and float(p["baseline"]) == float(base["baseline"])
    return points


def pareto_front(points: list[dict]) -> list[int]:
    """Indices of the points not dominated in (time lower, PSNR higher); points without a PSNR, points at another
    image size than the base (``comparable`` false) and the oracle (it uses the truth) are left out."""
    scored = [
        (i, p["time_ms"], p["psnr"])
        for i, p in enumerate(points)
        if p.get("psnr") is not None and p.get("comparable", True) and p["family"] != "oracle"
    ]
    front = []
    for i, t, q in scored:
        dominated = any(t2 <= t and q2 >= q and (t2 < t or q2 > q) for j, t2, q2 in scored if j != i)
        if not dominated:
            front.append(i)
    return sorted(front, key=lambda i: points[i]["time_ms"])


def recommend(points: list[dict], rule_db: float = 0.5) -> dict:
    """The fastest synthesis point within ``rule_db`` dB of the best synthesis PSNR."""
    synth = [
        (i, p)
        for i, p in enumerate(points)
        if p["family"] == "synthesis" and p.get("psnr") is not None and p.get("comparable", True)
    ]
    rule = (
        f"the fastest synthesis configuration within {rule_db:g} dB of the best synthesis PSNR (at the base image size)"
    )
    if not synth:
        return {"rule": rule, "index": None, "reason": "no synthesis point has a PSNR"}
    best = max(p["psnr"] for _, p in synth)
    i, p = min(((i, p) for i, p in synth if p["psnr"] >= best - rule_db), key=lambda ip: ip[1]["time_ms"])
    faster_better = [
        q["label"]
        for q in points
        if q["family"] == "raycast"
        and q.get("psnr") is not None
        and q.get("comparable", True)
        and q["time_ms"] <= p["time_ms"]
        and q["psnr"] >= p["psnr"]
    ]
    return {
        "rule": rule,
        "index": i,
        "label": p["label"],
        "best_psnr": best,
        "psnr": p["psnr"],
        "time_ms": p["time_ms"],
        "config": {k: p[k] for k in AXES},
        "raycast_points_faster_and_better": faster_better,
    }
