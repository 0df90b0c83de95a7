"""The benchmark registry: every benchmark of lfnet is one :class:`Benchmark`, found in :mod:`lfnet.bench.entries`.

As asv finds its suites in one folder, the registry finds its entries in one package: every module of
``lfnet/bench/entries/`` that defines ``BENCHMARK`` (or ``BENCHMARKS``, a list) is an entry. An entry declares a
full size (the run of record) and a smoke size (seconds: what the tests and ``lfnet-bench run all --smoke`` run),
and a ``measure(params, log)`` that returns a :class:`Measured`: its figures and targets (the record's envelope,
:mod:`lfnet.bench.record`) and its own fields (what its script wrote before the registry).

>>> b = Benchmark("demo", "adds numbers", "n", lambda p, log: Measured({"n": p["n"]}, {}), {"n": 3}, {"n": 1})
>>> b.params(smoke=True), b.params(smoke=False, overrides={"n": 5})
({'n': 1}, {'n': 5})
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Benchmark", "Measured", "benchmarks", "get"]

ENTRIES_PACKAGE = "lfnet.bench.entries"


@dataclass(frozen=True)
class Measured:
    """What one run measured: ``data`` (the benchmark's own fields, a script's ``--out`` file's top level),
    ``figures`` (``{name: lfnet.bench.record.figure(...)}``) and ``targets`` (``lfnet.bench.record.target(...)``)."""

    data: dict
    figures: dict
    targets: list = field(default_factory=list)


@dataclass(frozen=True)
class Benchmark:
    """One registered benchmark.

    Args:
        name: the name ``lfnet-bench run`` takes and the record's file name (``NAME.json``).
        purpose: one line: what it measures and why.
        sweeps: the scenes and settings it sweeps (one line).
        measure: ``measure(params, log) -> Measured``; ``params`` is ``full`` or ``smoke`` updated by overrides.
        full: the parameters of the run of record.
        smoke: the parameters of a run of seconds (required: the tests run every entry at this size).
        tables: ``tables(record) -> {table id: markdown}`` for ``docs/benchmarks.md`` (default: the figures and
            targets as two tables, :func:`lfnet.bench.tables.figure_table`).
        script: the ``scripts/`` file that runs this entry with its historical command line, if any.
        needs: what the entry needs beyond the core install (e.g. ``"chromium"``), checked by ``available``.
        available: ``available() -> None`` (it can run here) or the reason it cannot.
    """

    name: str
    purpose: str
    sweeps: str
    measure: Callable[[dict, Callable[[str], None]], Measured]
    full: Mapping[str, Any]
    smoke: Mapping[str, Any] | None
    tables: Callable[[dict], dict[str, str]] | None = None
    script: str | None = None
    available: Callable[[], str | None] | None = None

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").isalnum() or self.name == "all":
            raise ValueError(f"a benchmark name is letters, digits and '_' (not 'all'): {self.name!r}")
        if not self.purpose or "\n" in self.purpose:
            raise ValueError(f"benchmark {self.name!r}: the purpose is one line")
        if self.smoke is None:
            raise ValueError(f"benchmark {self.name!r} has no smoke size: every entry needs one (seconds)")

    def params(self, smoke: bool = False, overrides: Mapping[str, Any] | None = None) -> dict:
        """The parameters of a run: the smoke or the full set, updated by ``overrides`` (keys they know only)."""
        base = dict(self.smoke if smoke else self.full)
        unknown = set(overrides or {}) - set(self.full) - set(self.smoke)
        if unknown:
            raise ValueError(f"benchmark {self.name!r} has no parameter {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(sorted(set(self.full) | set(self.smoke)))}")  # fmt: skip
        return {**base, **(overrides or {})}

    def unavailable(self) -> str | None:
        """Why this entry cannot run here (a missing browser, ...), or ``None``."""
        return self.available() if self.available is not None else None


def _collect(module) -> list[Benchmark]:
    found = list(getattr(module, "BENCHMARKS", ()))
    if hasattr(module, "BENCHMARK"):
        found.append(module.BENCHMARK)
    return found


def benchmarks() -> dict[str, Benchmark]:
    """Every registered benchmark by name (the modules of :mod:`lfnet.bench.entries`, imported on call)."""
    pkg = importlib.import_module(ENTRIES_PACKAGE)
    out: dict[str, Benchmark] = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        for b in _collect(importlib.import_module(f"{ENTRIES_PACKAGE}.{info.name}")):
            if b.name in out:
                raise ValueError(f"two benchmarks are named {b.name!r}")
            out[b.name] = b
    return dict(sorted(out.items()))


def get(name: str) -> Benchmark:
    """The benchmark ``name``; an unknown name raises with the known ones."""
    found = benchmarks()
    if name not in found:
        raise KeyError(f"no benchmark {name!r}; known: {', '.join(found)}")
    return found[name]
