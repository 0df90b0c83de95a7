"""``lfnet-bench list | run NAME… [--smoke] [--out DIR] [--set KEY=VALUE …] | tables [--check]``.

``lfnet-bench`` with Hydra overrides instead (``lfnet-bench out=DIR only=head``, what ``make bench`` runs) is the
stage benchmark against VTK as before (:func:`lfnet.evaluation.bench.run_benchmark`, the entry ``stages``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

__all__ = ["COMMANDS", "main"]

#: the first arguments that select this command line (anything else goes to the Hydra form)
COMMANDS = ("list", "run", "tables")


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="lfnet-bench", description="lfnet's benchmarks: list, run, make the tables")
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="every benchmark with its purpose, what it sweeps and its sizes")
    run = sub.add_parser("run", help="run benchmarks; each writes DIR/NAME.json")
    run.add_argument("names", nargs="+", help="benchmark names, or 'all'")
    run.add_argument("--smoke", action="store_true", help="the smoke size (seconds each)")
    run.add_argument("--out", type=Path, default=Path("outputs/bench_records"), help="folder of the records")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a parameter (VALUE read as JSON when it parses)")  # fmt: skip
    tables = sub.add_parser("tables", help="regenerate the tables of docs/benchmarks.md from docs/results/bench/")
    tables.add_argument("--check", action="store_true", help="exit 1 if the page is not up to date")
    tables.add_argument("--page", type=Path, default=None)
    tables.add_argument("--records", type=Path, default=None)
    return ap


def main(argv: list[str] | None = None) -> int:
    from lfnet.bench.registry import benchmarks

    args = _parser().parse_args(argv)
    if args.command == "list":
        for b in benchmarks().values():
            why = b.unavailable()
            print(f"{b.name:18s} {b.purpose}" + (f"  [unavailable here: {why}]" if why else ""))
            print(f"{'':18s}   sweeps: {b.sweeps}")
            print(f"{'':18s}   full: {json.dumps(dict(b.full))}   smoke: {json.dumps(dict(b.smoke))}")
        return 0
    if args.command == "tables":
        from lfnet.bench.tables import update_page

        changed = update_page(page=args.page, records=args.records, check=args.check)
        if args.check and changed:
            print("docs/benchmarks.md is out of date with docs/results/bench/: run lfnet-bench tables")
            return 1
        print("up to date" if not changed else "tables written")
        return 0
    from lfnet.bench.run import run_benchmark

    known = benchmarks()
    names = list(known) if args.names == ["all"] else args.names
    unknown = [n for n in names if n not in known]
    if unknown:
        print(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(known)}", file=sys.stderr)
        return 2
    overrides = dict(kv.split("=", 1) for kv in args.overrides)
    failed, skipped, t0 = [], [], time.perf_counter()
    for name in names:
        b = known[name]
        why = b.unavailable()
        if why:
            print(f"[{name}] skipped: {why}")
            skipped.append(name)
            continue
        print(f"[{name}] {'smoke' if args.smoke else 'full'} run ...", flush=True)
        try:
            mine = {k: _value(v) for k, v in overrides.items() if k in set(b.full) | set(b.smoke)}
            rec = run_benchmark(b, smoke=args.smoke, overrides=mine, out=args.out)
        except Exception as exc:  # one failing entry does not stop the others; the exit status says so
            failed.append(name)
            print(f"[{name}] FAILED: {type(exc).__name__}: {exc}", file=sys.stderr)
            continue
        missed = [t["figure"] for t in rec["targets"] if t["passed"] is False]
        print(f"[{name}] {len(rec['figures'])} figures, {len(rec['targets'])} targets"
              + (f" (missed: {', '.join(missed)})" if missed else ""), flush=True)  # fmt: skip
    ran = len(names) - len(failed) - len(skipped)
    print(f"{ran} of {len(names)} ran in {time.perf_counter() - t0:.0f} s"
          + (f"; skipped (unavailable here): {', '.join(skipped)}" if skipped else "")
          + (f"; FAILED: {', '.join(failed)}" if failed else ""))  # fmt: skip
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
