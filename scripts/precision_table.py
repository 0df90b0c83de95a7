"""Print the Z-buffer → disparity round-trip error table of docs/conventions.md (markdown); the benchmark
``precision`` (``lfnet/bench/entries/precision.py``).

python scripts/precision_table.py
"""

from lfnet.bench.entries.precision import main

if __name__ == "__main__":
    main()
