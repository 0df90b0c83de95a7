"""The benchmark (same as ``lfnet-bench``): ``python scripts/benchmark.py [hydra overrides]``.

Writes ``bench.json`` with every stage's median time, the speed-up of synthesis over ray-casting the full
light field, and VTK's CPU ray caster on the same scenes. See docs/benchmarks.md.
"""

from lfnet.cli.bench import main

if __name__ == "__main__":
    main()
