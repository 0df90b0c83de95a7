"""The one timer of every benchmark: warm-up calls, timed repeats, and their spread (median, min, max).

pyperf's discipline (warm-ups that are not kept, then values whose median and extremes are reported) in-process:
a benchmark here times a call that needs a volume, a transfer function's tables and compiled kernels held in
memory, so pyperf's worker processes (which rebuild everything per process and parse their own command line) and
pytest-benchmark's fixture (which lives inside pytest) do not fit; ``docs/benchmarks.md`` says so too.

Every call is clocked by :meth:`lfnet.synthesis.timing.StageTimer.clock`, the pipeline's own clock (it synchronises
a CUDA device around the call), so a benchmark's milliseconds mean what ``timings.json``'s do.

>>> t = time_call(lambda: sum(range(100)), repeats=3)
>>> len(t.samples), t.min <= t.median <= t.max
(3, True)
>>> sorted(time_interleaved({"a": lambda: 1, "b": lambda: 2}, repeats=2))
['a', 'b']
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import torch

from lfnet.synthesis.timing import StageTimer

__all__ = ["Timing", "time_budget", "time_call", "time_interleaved", "time_paired"]


@dataclass(frozen=True)
class Timing:
    """Timed repeats of one call, in ms (wall clock); ``cpu_samples``: the same calls' process CPU time, when kept."""

    samples: tuple[float, ...]
    cpu_samples: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.samples:
            raise ValueError("a Timing needs at least one timed call")

    @property
    def median(self) -> float:
        return float(statistics.median(self.samples))

    @property
    def min(self) -> float:
        return float(min(self.samples))

    @property
    def max(self) -> float:
        return float(max(self.samples))

    @property
    def cpu_median(self) -> float | None:
        return float(statistics.median(self.cpu_samples)) if self.cpu_samples else None

    def scaled(self, factor: float) -> Timing:
        """The same repeats times ``factor`` (e.g. 1e-3 for seconds)."""
        return Timing(tuple(s * factor for s in self.samples), tuple(s * factor for s in self.cpu_samples))


def _clock(timer: StageTimer, fn: Callable[[], object], cpu: bool) -> tuple[float, float]:
    c0 = time.process_time()
    ms = timer.clock(fn)[1]
    return ms, 1e3 * (time.process_time() - c0) if cpu else 0.0


def time_call(
    fn: Callable[[], object],
    repeats: int = 5,
    warmup: int = 1,
    device: torch.device | str | None = None,
    cpu: bool = False,
) -> Timing:
    """``fn()`` called ``warmup`` times untimed (compiles kernels, fills caches), then ``repeats`` times timed.

    Args:
        fn: the call to time (its result is discarded).
        repeats: timed calls (at least 1).
        warmup: untimed calls first.
        device: synchronised around each call when it is a CUDA device.
        cpu: also keep each call's process CPU time (``Timing.cpu_samples``).
    """
    for _ in range(max(0, warmup)):
        fn()
    timer = StageTimer(device)
    got = [_clock(timer, fn, cpu) for _ in range(max(1, repeats))]
    return Timing(tuple(w for w, _ in got), tuple(c for _, c in got) if cpu else ())


def time_interleaved(
    fns: Mapping[str, Callable[[], object]],
    repeats: int = 5,
    warmup: int = 1,
    device: torch.device | str | None = None,
    cpu: bool = False,
) -> dict[str, Timing]:
    """Several calls timed in rounds (one call of each per round, after ``warmup`` calls of each), so that a
    machine whose speed drifts slows them all alike; ``{name: Timing}``."""
    for _ in range(max(0, warmup)):
        for f in fns.values():
            f()
    timer = StageTimer(device)
    got: dict[str, list[tuple[float, float]]] = {k: [] for k in fns}
    for _ in range(max(1, repeats)):
        for k, f in fns.items():
            got[k].append(_clock(timer, f, cpu))
    return {k: Timing(tuple(w for w, _ in v), tuple(c for _, c in v) if cpu else ()) for k, v in got.items()}


def time_paired(
    fn: Callable[[], object], ref: Callable[[], object], repeats: int = 5, warmup: int = 1, device=None
) -> tuple[Timing, Timing]:
    """``fn`` and ``ref`` timed alternately (:func:`time_interleaved`): their ratio is steadier than either time."""
    t = time_interleaved({"fn": fn, "ref": ref}, repeats, warmup, device)
    return t["fn"], t["ref"]


def time_budget(fn: Callable[[], object], budget_s: float, max_repeats: int, warmup: int = 1) -> Timing:
    """Repeats of ``fn()`` while within ``budget_s`` seconds (at least one, at most ``max_repeats``), after the
    warm-up; a warm-up call longer than the budget is itself the one measurement (slightly pessimistic)."""
    timer = StageTimer(None)
    first = [timer.clock(fn)[1] for _ in range(max(1, warmup))]
    if first[-1] > 1e3 * budget_s:
        return Timing((first[-1],))
    samples: list[float] = []
    t_start = time.perf_counter()
    while len(samples) < max(1, max_repeats) and (not samples or time.perf_counter() - t_start < budget_s):
        samples.append(timer.clock(fn)[1])
    return Timing(tuple(samples))
