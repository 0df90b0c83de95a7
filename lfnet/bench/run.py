"""Running registered benchmarks: one record per run (``DIR/NAME.json``), validated before it is written.

``lfnet-bench run NAME… [--smoke] [--out DIR]`` and each ``scripts/bench_*.py`` call :func:`run_benchmark`; a
script with ``--out FILE`` writes the same record at ``FILE`` (:func:`run_to_file`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from lfnet.bench.record import envelope, merge, validate
from lfnet.bench.registry import Benchmark, get
from lfnet.jsonio import write_json

__all__ = ["RecordError", "run_benchmark", "run_to_file"]


class RecordError(ValueError):
    """A benchmark's record does not match the format (:func:`lfnet.bench.record.validate`)."""


def run_benchmark(
    bench: Benchmark | str,
    smoke: bool = False,
    overrides: Mapping[str, Any] | None = None,
    out: str | Path | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Run one benchmark and return its record (envelope and own fields, :func:`lfnet.bench.record.merge`).

    Args:
        bench: the entry or its name.
        smoke: the smoke size instead of the full one.
        overrides: parameters replacing the size's own.
        out: a folder: the record is written to ``out/NAME.json``.
        log: progress lines.
    """
    bench = get(bench) if isinstance(bench, str) else bench
    params = bench.params(smoke, overrides)
    t0 = time.perf_counter()
    got = bench.measure(params, log)
    wall = time.perf_counter() - t0
    settings = {**params, "size": "smoke" if smoke else "full"}
    record = merge(got.data, envelope(bench.name, settings, got.figures, got.targets))
    record["wall_s"] = wall
    problems = validate(record)
    if problems:
        raise RecordError(f"benchmark {bench.name!r} wrote an invalid record: " + "; ".join(problems))
    if out is not None:
        path = Path(out) / f"{bench.name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(path, record, indent=1, default=str)
        log(f"wrote {path} ({wall:.1f} s)")
    return record


def run_to_file(bench: Benchmark | str, params: Mapping[str, Any], path: str | Path, log=print) -> dict:
    """A script's run: ``params`` (its command line) as overrides of the full size, the record written at ``path``
    (the script's own fields at the top level, the envelope beside them)."""
    bench = get(bench) if isinstance(bench, str) else bench
    record = run_benchmark(bench, smoke=False, overrides=params, log=log)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, record, indent=1, default=str)
    log(f"wrote {path} ({record['wall_s']:.0f} s)")
    return record
