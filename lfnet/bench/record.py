"""The one record format of every benchmark run (DESIGN §8 "Benchmark records").

A run writes ``DIR/NAME.json``::

    {"name", "commit", "date", "machine", "settings",
     "figures": {figure: {"value", "unit", "median", "min", "max"}},
     "targets": [{"figure", "target", "passed"}]}

beside the benchmark's own fields (what its script wrote before the registry, kept at the top level so that its
readers keep working; one of those whose name is an envelope key moves to ``KEY_detail``).

- ``value`` is the figure itself (a time: its median); ``median``/``min``/``max`` the spread over the repeats it was
  measured in (one measurement: all three equal ``value``; a median whose repeats were not kept: ``min`` and
  ``max`` ``null``). A
  figure that could not be measured has ``value: null`` and a ``"reason"``.
- A target holds a figure to a bound: ``"target": ">= 35"`` (the figure's unit), ``passed`` true or false, or
  ``null`` with a ``"reason"`` when the figure was not measured.

>>> f = {"psnr": figure(36.2, "dB")}
>>> target(f, "psnr", ">=", 35)
{'figure': 'psnr', 'target': '>= 35', 'passed': True}
>>> validate({"name": "x"})[:1]
['missing key: commit']
"""

from __future__ import annotations

import datetime
import math
import operator
import platform
from collections.abc import Mapping
from numbers import Real

import torch

from lfnet.bench.timing import Timing
from lfnet.evaluation.provenance import environment, git_commit

__all__ = ["ENVELOPE_KEYS", "envelope", "figure", "figures_from", "median_figure", "merge", "target", "validate"]

#: the keys every record has, in this order
ENVELOPE_KEYS = ("name", "commit", "date", "machine", "settings", "figures", "targets")
FIGURE_KEYS = ("value", "unit", "median", "min", "max")
_OPS = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt, "==": operator.eq}


def _num(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def figure(
    value,
    unit: str,
    spread: Timing | list | tuple | None = None,
    reason: str | None = None,
    bounds: tuple[float, float] | list | None = None,
) -> dict:
    """One figure: ``value`` in ``unit``, with the spread of its repeats.

    Args:
        value: the figure (a number; ``None`` or non-finite: not measured, give ``reason``), or a
            :class:`~lfnet.bench.timing.Timing` (its median is the value, the unit then usually ``"ms"``).
        unit: e.g. ``"ms"``, ``"dB"``, ``"x"`` (a ratio), ``"bytes"``, ``""`` (a count or an index).
        spread: the repeats (a ``Timing`` or the raw values); ``None``: a single measurement (median, min and max
            equal ``value``).
        reason: why ``value`` is missing.
        bounds: ``(min, max)`` of the repeats behind ``value`` (a median) when only those were kept.
    """
    if isinstance(value, Timing):
        spread, value = value, value.median
    v = _num(value)
    if v is None:
        return {"value": None, "unit": unit, "median": None, "min": None, "max": None,
                "reason": reason or ("not finite" if value is not None else "not measured")}  # fmt: skip
    if bounds is not None:
        lo, hi = (_num(b) for b in bounds)
        return {"value": v, "unit": unit, "median": v, "min": lo, "max": hi}
    if spread is None:
        return {"value": v, "unit": unit, "median": v, "min": v, "max": v}
    if isinstance(spread, Timing):
        return {"value": v, "unit": unit, "median": spread.median, "min": spread.min, "max": spread.max}
    vals = [float(s) for s in spread if _num(s) is not None]
    if not vals:
        return {"value": v, "unit": unit, "median": None, "min": None, "max": None}
    vals.sort()
    n = len(vals)
    med = vals[n // 2] if n % 2 else 0.5 * (vals[n // 2 - 1] + vals[n // 2])
    return {"value": v, "unit": unit, "median": med, "min": vals[0], "max": vals[-1]}


def median_figure(value, unit: str, reason: str | None = None) -> dict:
    """A figure that is a median whose repeats were not kept (e.g. :func:`lfnet.synthesis.pipeline.time_synthesis`'s
    stage medians): ``min`` and ``max`` are ``null``."""
    out = figure(value, unit, reason=reason)
    if out["value"] is not None:
        out["min"] = out["max"] = None
    return out


def figures_from(rows: Mapping[str, object], unit: str) -> dict:
    """``{name: figure(value, unit)}`` for a flat mapping of numbers (``None`` values become unmeasured figures)."""
    return {k: figure(v, unit) for k, v in rows.items()}


def target(figures: Mapping[str, dict], name: str, op: str, bound: float) -> dict:
    """The target ``figure op bound`` checked against ``figures[name]`` (``op``: ``>=``, ``<=``, ``>``, ``<``)."""
    if op not in _OPS:
        raise ValueError(f"unknown comparison {op!r}; known: {', '.join(_OPS)}")
    out = {"figure": name, "target": f"{op} {bound:g}"}
    value = figures.get(name, {}).get("value")
    if value is None:
        return {**out, "passed": None, "reason": "not measured" if name in figures else "no such figure"}
    return {**out, "passed": bool(_OPS[op](value, bound))}


def machine(device: torch.device | str = "cpu") -> dict:
    """Where the run happened (:func:`lfnet.evaluation.provenance.environment`, the host and the platform)."""
    return {"host": platform.node(), "platform": platform.platform(), **environment(torch.device(device))}


def envelope(name: str, settings: Mapping, figures: Mapping, targets: list, device="cpu") -> dict:
    """The record's keys (:data:`ENVELOPE_KEYS`) for a run that just finished, commit and machine filled in."""
    sha = git_commit()
    return {
        "name": name,
        "commit": sha["commit"],
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "machine": {**machine(device), "commit_dirty": sha["dirty"]},
        "settings": dict(settings),
        "figures": dict(figures),
        "targets": list(targets),
    }


def merge(data: Mapping, env: Mapping) -> dict:
    """The file a benchmark writes: the envelope and, beside it, the benchmark's own fields (one named like an
    envelope key moves to ``KEY_detail``)."""
    out = dict(env)
    for k, v in data.items():
        out[f"{k}_detail" if k in ENVELOPE_KEYS else k] = v
    return out


def _is_num(x) -> bool:
    return isinstance(x, Real) and not isinstance(x, bool) and math.isfinite(float(x))


def validate(record: Mapping) -> list[str]:
    """What is wrong with ``record`` against the format (module docstring); an empty list: nothing."""
    problems = [f"missing key: {k}" for k in ENVELOPE_KEYS if k not in record]
    if problems:
        return problems
    if not isinstance(record["name"], str) or not record["name"]:
        problems.append("name: not a non-empty string")
    if record["commit"] is not None and not (isinstance(record["commit"], str) and len(record["commit"]) >= 7):
        problems.append("commit: not a git sha (or null outside a checkout)")
    try:
        datetime.datetime.fromisoformat(record["date"])
    except (TypeError, ValueError):
        problems.append(f"date: not an ISO date ({record['date']!r})")
    shapes = [
        f"{key}: not an object" for key in ("machine", "settings", "figures") if not isinstance(record[key], Mapping)
    ]
    if shapes:
        return problems + shapes
    if not record["figures"]:
        problems.append("figures: none")
    for name, f in record["figures"].items():
        where = f"figures[{name!r}]"
        if not isinstance(f, Mapping):
            problems.append(f"{where}: not an object")
            continue
        problems += [f"{where}: missing {k}" for k in FIGURE_KEYS if k not in f]
        if any(k not in f for k in FIGURE_KEYS):
            continue
        if not isinstance(f["unit"], str):
            problems.append(f"{where}: unit not a string")
        if f["value"] is None:
            if not f.get("reason"):
                problems.append(f"{where}: value null without a reason")
            continue
        if not _is_num(f["value"]):
            problems.append(f"{where}: value not a finite number")
        spread = [f[k] for k in ("min", "median", "max")]
        if f["min"] is None and f["max"] is None and (f["median"] is None or _is_num(f["median"])):
            continue  # repeats not kept (median_figure)
        if not all(_is_num(s) for s in spread):
            problems.append(f"{where}: median/min/max not all numbers (or all null)")
        elif not spread[0] <= spread[1] <= spread[2]:
            problems.append(f"{where}: not min <= median <= max")
    if not isinstance(record["targets"], list):
        return [*problems, "targets: not a list"]
    for i, t in enumerate(record["targets"]):
        where = f"targets[{i}]"
        if not isinstance(t, Mapping) or any(k not in t for k in ("figure", "target", "passed")):
            problems.append(f"{where}: needs figure, target, passed")
            continue
        if t["figure"] not in record["figures"]:
            problems.append(f"{where}: no figure {t['figure']!r}")
        if not isinstance(t["target"], str):
            problems.append(f"{where}: target not a string")
        if t["passed"] is None:
            if not t.get("reason"):
                problems.append(f"{where}: passed null without a reason")
        elif not isinstance(t["passed"], bool):
            problems.append(f"{where}: passed not a bool")
    return problems
