"""The one JSON writer of every output file (``metrics.json``, ``timings.json``, ``bench*.json``, ``sweep.json`` …).

DESIGN §6: every number written is valid JSON — no ``NaN`` or ``Infinity``. An undefined score is ``null`` next to a
``"reason"`` (:mod:`lfnet.metrics` builds those); this module does not paper over a ``NaN`` that reaches it, it
refuses it (``allow_nan=False``), naming where in the document it sits, so a regression fails loudly in the test
that writes the file instead of producing a file that ``json.loads`` of a strict reader rejects.

>>> dumps({"psnr": None, "reason": "identical"})
'{"psnr": null, "reason": "identical"}'
>>> dumps({"a": [1.0, float("nan")]})
Traceback (most recent call last):
...
ValueError: not valid JSON: a non-finite number (nan) at a[1]; write null with a reason instead
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path

__all__ = ["dumps", "finite_or_none", "first_non_finite", "write_json"]


def first_non_finite(obj, path: str = "") -> tuple[str, float] | None:
    """``(where, value)`` of the first NaN/±inf float in a nested structure of dicts, lists and tuples, else ``None``.

    >>> first_non_finite({"x": {"y": [0.0, float("inf")]}})
    ('x.y[1]', inf)
    """
    if isinstance(obj, float):
        return None if math.isfinite(obj) else (path or "<top>", obj)
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            hit = first_non_finite(v, f"{path}.{k}" if path else str(k))
            if hit:
                return hit
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            hit = first_non_finite(v, f"{path}[{i}]")
            if hit:
                return hit
    return None


def dumps(obj, *, indent: int | None = None, default=None) -> str:
    """``json.dumps(obj, allow_nan=False)``; a non-finite number raises a ``ValueError`` that says where it is.

    ``default`` is ``json.dumps``'s (e.g. ``str`` for paths and other objects in a config).
    """
    try:
        return json.dumps(obj, indent=indent, default=default, allow_nan=False)
    except ValueError as exc:
        if "out of range float" not in str(exc).lower():
            raise
        # numpy floats and objects turned into floats by ``default`` also end up here: find it in a plain copy
        plain = json.loads(json.dumps(obj, default=default))
        hit = first_non_finite(plain)
        where = f" ({hit[1]}) at {hit[0]}" if hit else ""
        raise ValueError(f"not valid JSON: a non-finite number{where}; write null with a reason instead") from exc


def write_json(path: str | os.PathLike, obj, *, indent: int | None = 2, default=None) -> Path:
    """Write ``obj`` as strict JSON (see :func:`dumps`) to ``path``; returns the path. Nothing is written when a
    number is not finite."""
    text = dumps(obj, indent=indent, default=default)
    path = Path(path)
    path.write_text(text)
    return path


def finite_or_none(x) -> float | None:
    """``float(x)`` when finite, else ``None`` (for timings and rates that may be undefined; give a reason next to it).

    >>> finite_or_none(2), finite_or_none(float("inf")), finite_or_none(None)
    (2.0, None, None)
    """
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None
