"""Where the reference views go, and how many a scene needs (``references=1|N|auto``, DESIGN §6).

One reference warped to a wide sweep stretches and disoccludes: the misplacement grows with the view's distance
from the reference. N references cut that distance. They are placed so that the largest distance from any view to
its nearest reference is smallest:

* a line of views (a ``1×N`` device sweep, or one row or column): the centres of N equal segments;
* a grid: a sub-grid ``nr × nc = N`` of such centres on each axis, the factorisation with the smallest largest
  distance (ties: the squarer one).

``references=1`` is the grid's own reference view ``(rows // 2, cols // 2)``, today's synthesis.

**The ``auto`` rule.** From a cheap probe of the centre reference (a cast at a quarter of the resolution), take
the spread of the disparity of the surfaces it meets, ``D`` pixels per grid step (the 1st to 99th percentile of
the rays that meet something, at full resolution). A view ``δ`` grid steps from its reference sees near and far
content moved ``D·δ`` pixels apart: that is the most it can be stretched or disoccluded. ``auto`` picks the
smallest N whose largest view-to-reference distance ``δ_max(N)`` keeps ``D·δ_max(N)`` within
:data:`AUTO_BOUND_PX` (3 px; the default 8×8 head at 256² has ``D·δ_max(1) ≈ 1.7`` px and keeps one reference, at
4× its baseline 6.7 px and takes a 2×3 sub-grid), and never more than :data:`AUTO_MAX_FRACTION` of the views
(beyond that, ray-casting every view costs about the same).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "AUTO_BOUND_PX",
    "AUTO_MAX_FRACTION",
    "CANDIDATE_REACH",
    "ReferencePlan",
    "auto_references",
    "axis_positions",
    "max_distance",
    "nearest_references",
    "place_references",
]

#: ``auto``: the most a view may see near and far content moved apart, in pixels, from its nearest reference
AUTO_BOUND_PX = 3.0
#: ``auto``: at most this share of the views are references
AUTO_MAX_FRACTION = 0.25
#: a target view's candidates lie within this factor of its nearest reference's distance (line, grid)
CANDIDATE_REACH = (3.0, 2.0)


@dataclass(frozen=True)
class ReferencePlan:
    """Which views are references, and why (``timings.json["references"]``).

    Attributes:
        views: the reference views' indices (view-index order ``row·cols + col``), ascending.
        layout: ``(nr, nc)``, the sub-grid of references.
        rule: how N was chosen: ``{"mode": "fixed"|"auto", ...}`` with the ``auto`` rule's numbers.
    """

    views: tuple[int, ...]
    layout: tuple[int, int]
    rule: dict = field(default_factory=dict)

    @property
    def count(self) -> int:
        return len(self.views)

    def to_dict(self) -> dict:
        return {"count": self.count, "views": list(self.views), "layout": list(self.layout), "rule": self.rule}


def axis_positions(length: int, n: int) -> list[int]:
    """``n`` positions on ``0 … length−1`` at the centres of ``n`` equal segments (``n = 1``: ``length // 2``).

    >>> axis_positions(8, 1), axis_positions(8, 2), axis_positions(48, 3)
    ([4], [2, 6], [8, 24, 40])
    """
    if not 1 <= n <= length:
        raise ValueError(f"cannot place {n} references on an axis of {length} views")
    return [(2 * i + 1) * length // (2 * n) for i in range(n)]


def _axis_distance(length: int, positions: list[int]) -> np.ndarray:
    """``[length]``: each position's distance (grid steps) to its nearest reference on the axis."""
    p = np.asarray(positions)[None, :]
    return np.abs(np.arange(length)[:, None] - p).min(axis=1).astype(np.float64)


def max_distance(grid: tuple[int, int], layout: tuple[int, int]) -> float:
    """The largest distance (grid steps, Euclidean) from a view of ``grid`` to its nearest reference of the
    ``layout`` sub-grid.

    >>> max_distance((8, 8), (1, 1)), max_distance((1, 48), (1, 3))
    (5.656854249492381, 8.0)
    """
    rows, cols = grid
    dr = _axis_distance(rows, axis_positions(rows, layout[0]))
    dc = _axis_distance(cols, axis_positions(cols, layout[1]))
    return float(math.hypot(dr.max(), dc.max()))


def _layouts(grid: tuple[int, int], n: int) -> list[tuple[int, int]]:
    rows, cols = grid
    return [(nr, n // nr) for nr in range(1, n + 1) if n % nr == 0 and nr <= rows and n // nr <= cols]


def _views(grid: tuple[int, int], layout: tuple[int, int]) -> tuple[int, ...]:
    rows, cols = grid
    return tuple(sorted(r * cols + c for r in axis_positions(rows, layout[0]) for c in axis_positions(cols, layout[1])))


def place_references(grid: tuple[int, int], n: int) -> ReferencePlan:
    """N references on ``grid`` (module docstring); ``n = 1`` is the grid's reference view.

    >>> place_references((1, 48), 3).views, place_references((8, 8), 4).views
    ((8, 24, 40), (18, 22, 50, 54))

    Raises:
        ValueError: ``n`` below 1, above the number of views, or with no ``nr × nc`` sub-grid that fits.
    """
    rows, cols = grid
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"references must be a positive integer or 'auto'; got {n!r}")
    if n > rows * cols:
        raise ValueError(f"references={n} is more than the {rows}x{cols} grid's {rows * cols} views")
    layouts = _layouts(grid, n)
    if not layouts:
        fits = [k for k in range(1, rows * cols + 1) if _layouts(grid, k)]
        near = min(fits, key=lambda k: (abs(k - n), k))
        raise ValueError(
            f"references={n} does not tile the {rows}x{cols} grid as nr x nc; the nearest that does: {near}"
        )
    best = min(layouts, key=lambda lo: (max_distance(grid, lo), abs(lo[0] - lo[1])))
    return ReferencePlan(_views(grid, best), best, {"mode": "fixed", "max_distance": max_distance(grid, best)})


def auto_references(grid: tuple[int, int], spread_px: float, bound_px: float = AUTO_BOUND_PX,
                    max_fraction: float = AUTO_MAX_FRACTION) -> ReferencePlan:  # fmt: skip
    """The ``auto`` rule (module docstring): the fewest references with ``spread_px · δ_max(N) ≤ bound_px``.

    Args:
        grid: ``(rows, cols)``.
        spread_px: ``D``, the spread of the reference's disparity, pixels per grid step.

    >>> auto_references((8, 8), 0.3).count, auto_references((8, 8), 1.2).count, auto_references((1, 48), 0.3).count
    (1, 6, 2)
    """
    rows, cols = grid
    cap = max(1, int(max_fraction * rows * cols))
    spread = float(spread_px) if math.isfinite(spread_px) else 0.0
    options = sorted(
        ((nr * nc, max_distance(grid, (nr, nc)), abs(nr - nc), (nr, nc))
         for nr in range(1, rows + 1) for nc in range(1, cols + 1) if nr * nc <= cap),
        key=lambda o: (o[0], o[1], o[2]),
    )  # fmt: skip
    chosen = next((o for o in options if spread * o[1] <= bound_px), None)
    capped = chosen is None
    if capped:  # no count within the cap meets the bound: the cap's best layout
        chosen = min((o for o in options if o[0] == max(p[0] for p in options)), key=lambda o: o[1])
    layout = chosen[3]
    rule = {"mode": "auto", "spread_px": spread, "bound_px": float(bound_px), "max_distance": chosen[1],
            "misplacement_px": spread * chosen[1], "misplacement_px_one": spread * max_distance(grid, (1, 1)),
            "cap": cap, "capped": capped}  # fmt: skip
    return ReferencePlan(_views(grid, layout), layout, rule)


def nearest_references(grid: tuple[int, int], views: tuple[int, ...], k: int | None = None,
                       reach: float | None = None) -> list[list[tuple[int, float]]]:  # fmt: skip
    """For every view of ``grid``: its nearest references as ``(slot in views, distance in grid steps)``, nearest
    first, at most ``k`` (default: 2 on a line of views, 4 on a grid) and none farther than ``reach`` times the
    nearest one's distance (a reference that far sees the view worse everywhere than the nearest one, and its
    warp and score would cost as much). A reference view lists only itself.

    >>> nearest_references((1, 5), (1, 3))[2]
    [(0, 1.0), (1, 1.0)]
    """
    rows, cols = grid
    line = min(rows, cols) == 1
    if k is None:
        k = 2 if line else 4
    if reach is None:
        reach = CANDIDATE_REACH[0] if line else CANDIDATE_REACH[1]
    pos = np.array([(v // cols, v % cols) for v in views], dtype=np.float64)
    out = []
    for v in range(rows * cols):
        d = np.hypot(pos[:, 0] - v // cols, pos[:, 1] - v % cols)
        order = np.lexsort((np.arange(len(views)), d))[:k]
        if d[order[0]] == 0.0:
            out.append([(int(order[0]), 0.0)])
        else:
            out.append([(int(i), float(d[i])) for i in order if d[i] <= reach * d[order[0]] + 1e-9])
    return out
