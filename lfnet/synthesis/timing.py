"""The one definition of every synthesis stage's time, and the one timer that measures it.

``lfnet-synth``, ``lfnet-bench``, ``lfnet-eval`` (Table 1) and the speed/accuracy sweep all report the stages
of :data:`TIMING_KEYS` from :class:`StageTimer` (inside :func:`lfnet.synthesis.pipeline.synthesise`), so a key
means the same thing in every file:

``render_reference``
    ray-casting the reference view, colour and opacity only (with ``references > 1``: every reference view, in one
    pass, and ``auto``'s quarter-resolution probe).
``depth_heuristic``
    what tracking the depth heuristic adds to that ray cast (it is evaluated inside the marching loop, so it
    is measured as a difference: the cast with the heuristic minus the same cast without it, ≥ 0).
    ``render_reference + depth_heuristic`` is the time of the cast that synthesis actually does.
``layers``
    what splitting the rays into depth layers adds to that cast (``layers=K > 1``; measured the same way: the
    layered cast minus the cast with the heuristic only; 0 for single-depth synthesis).
``disparity``
    Z-buffer (or eye depth) → disparity, the paper's eqs. 1–3.
``warp``
    the backward warp of every view, with its refinement steps (with layers: every layer's warp and their
    front-to-back compositing; with several references: every reference's warp, the reliability scores of its
    reads and their blend, split in ``timings.json["references"]["ms"]``).
``recast``
    selective exact re-casting (:mod:`lfnet.synthesis.recast`): the reliability score, the choice of pixels and
    ray-casting them (0 when ``recast=0``; with several references the score is the blend's, already in ``warp``).
``cnn``
    the residual network and adding its residual (0 without a network).
``total``
    the sum of the stages: the time of one synthesis.

The colour-only (and, with layers, the heuristic-only) cast that splits those out is a measurement, not a stage:
it is not in ``total`` and its result is discarded. :func:`median_ms` and :func:`median_stages` give medians over
repeated calls, always after one warm-up call (the first call compiles the CPU kernels).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterable, Mapping
from contextlib import contextmanager

import torch

__all__ = [
    "STAGE_KEYS",
    "TIMING_KEYS",
    "StageTimer",
    "median_ms",
    "median_stages",
    "paired_difference_ms",
    "with_total",
]

#: the stages of one synthesis, in pipeline order (DESIGN §4)
TIMING_KEYS = ("render_reference", "depth_heuristic", "layers", "disparity", "warp", "recast", "cnn")
#: the stages and their sum
STAGE_KEYS = (*TIMING_KEYS, "total")


def _sync(device: torch.device | None) -> None:
    if device is not None and device.type == "cuda":
        torch.cuda.synchronize(device)


class StageTimer:
    """Wall-clock stage times in ms, the device synchronised around each stage (CUDA work is asynchronous).

    >>> t = StageTimer("cpu")
    >>> with t("disparity"):
    ...     _ = sum(range(10))
    >>> sorted(t.stages())[:2], t.stages()["cnn"], with_total(t.stages())["total"] == t.ms["disparity"]
    (['cnn', 'depth_heuristic'], 0.0, True)
    """

    def __init__(self, device: torch.device | str | None = "cpu") -> None:
        self.device = torch.device(device) if device is not None else None
        self.ms: dict[str, float] = {}
        #: ``(with heuristic, colour only)`` ms of each reference cast
        self.casts: list[tuple[float, float]] = []

    def clock(self, fn: Callable[[], object]) -> tuple[object, float]:
        """``(fn(), ms)`` for one synchronised call (recorded under no stage)."""
        _sync(self.device)
        t0 = time.perf_counter()
        out = fn()
        _sync(self.device)
        return out, 1e3 * (time.perf_counter() - t0)

    @contextmanager
    def __call__(self, name: str):
        _sync(self.device)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            _sync(self.device)
            self.ms[name] = self.ms.get(name, 0.0) + 1e3 * (time.perf_counter() - t0)

    def reference_cast(
        self,
        with_heuristic: Callable[[], object],
        colour_only: Callable[[], object] | None,
        heuristic_only: Callable[[], object] | None = None,
    ):
        """Run the reference ray cast ``with_heuristic()`` (its result is returned) and split its time into
        ``render_reference`` and ``depth_heuristic`` by one extra, untimed-for-``total`` call of
        ``colour_only()`` (see the module docstring). With layers, ``with_heuristic`` is the layered cast and
        ``heuristic_only()`` the same cast without layers, which splits out ``layers``."""
        res, t_with = self.clock(with_heuristic)
        # without a colour-only cast (interactive use: one cast per frame) the whole cast is render_reference
        t_plain = self.clock(colour_only)[1] if colour_only is not None else t_with
        t_heur = t_with if heuristic_only is None else self.clock(heuristic_only)[1]
        self.casts.append((t_with, t_plain, t_heur))  # raw: medians over calls split more robustly (median_stages)
        layers = min(max(0.0, t_with - t_heur), t_with)  # noise can make one call's difference negative
        extra = min(max(0.0, t_with - layers - t_plain), t_with - layers)
        self.ms["render_reference"] = self.ms.get("render_reference", 0.0) + t_with - layers - extra
        self.ms["depth_heuristic"] = self.ms.get("depth_heuristic", 0.0) + extra
        self.ms["layers"] = self.ms.get("layers", 0.0) + layers
        return res

    def stages(self) -> dict[str, float]:
        """Every key of :data:`TIMING_KEYS` (stages that did not run: 0); :func:`with_total` adds their sum."""
        return {k: self.ms.get(k, 0.0) for k in TIMING_KEYS}


def with_total(stages: Mapping[str, float]) -> dict[str, float]:
    """The stages of :data:`TIMING_KEYS` and ``total``, their sum."""
    out = {k: float(stages.get(k, 0.0)) for k in TIMING_KEYS}
    out["total"] = sum(out.values())
    return out


def median_ms(fn: Callable[[], object], repeats: int, device: torch.device | None = None) -> float:
    """Median wall time of ``fn()`` in ms over ``repeats`` calls (after one untimed warm-up call)."""
    fn()
    timer = StageTimer(device)
    return statistics.median(timer.clock(fn)[1] for _ in range(max(1, repeats)))


def paired_difference_ms(
    base: Callable[[], object], other: Callable[[], object], repeats: int, device: torch.device | None = None
) -> float:
    """Median over interleaved pairs of ``time(other) − time(base)`` in ms (after one warm-up of each), robust to
    a machine whose speed drifts between the calls."""
    base()
    other()
    timer = StageTimer(device)
    return statistics.median(timer.clock(other)[1] - timer.clock(base)[1] for _ in range(max(3, repeats)))


def median_stages(runs: Iterable[Mapping[str, float]], casts: Iterable[tuple[float, ...]] = ()) -> dict[str, float]:
    """Per-key medians of several calls' stage dicts (``total`` recomputed as the sum of the median stages, so
    the stages still add up).

    ``casts``: the calls' raw ``(with heuristic [and layers], colour only[, heuristic only])`` reference-cast
    times. Given, ``layers`` is the median of ``with − heuristic only`` and ``depth_heuristic`` that of
    ``heuristic only − colour only`` (each clamped at 0 only then, so noise that makes single pairs negative does
    not push the median to 0), and ``render_reference`` the median cast minus both.
    """
    runs = list(runs)
    if not runs:
        raise ValueError("median_stages needs at least one run")
    out = {k: statistics.median(r.get(k, 0.0) for r in runs) for k in TIMING_KEYS}
    casts = [(c[0], c[1], c[2] if len(c) > 2 else c[0]) for c in casts]
    if casts:
        t_with = statistics.median(w for w, _, _ in casts)
        layers = min(max(0.0, statistics.median(w - h for w, _, h in casts)), t_with)
        extra = min(max(0.0, statistics.median(h - p for _, p, h in casts)), t_with - layers)
        out["render_reference"], out["depth_heuristic"], out["layers"] = t_with - layers - extra, extra, layers
    return with_total(out)
