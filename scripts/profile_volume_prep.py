"""Where the time and memory go before the first light field of a large volume: the benchmark ``volume_prep``
(``lfnet/bench/entries/volume_prep.py``).

    python scripts/profile_volume_prep.py --sizes 128 256 512 --out runs/profile_volume_prep.json
"""

from lfnet.bench.entries.volume_prep import main, write_ct  # noqa: F401  (write_ct: older callers import it here)

if __name__ == "__main__":
    main()
