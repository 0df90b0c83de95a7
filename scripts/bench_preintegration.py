"""Pre-integration vs plain sampling vs jitter: the benchmark ``preintegration``
(``lfnet/bench/entries/preintegration.py``).

Usage: ``python scripts/bench_preintegration.py --out bench_preintegration.json [--shape 128] [--size 256]``;
``--table FILE`` prints the markdown tables of ``docs/benchmarks.md`` from a result.
"""

from lfnet.bench.entries.preintegration import main, mni_path  # noqa: F401  (mni_path: older callers import it here)

if __name__ == "__main__":
    raise SystemExit(main())
