"""Write ``docs/phantoms.png``: mid-slices and a MIP of three head and three heart phantoms
(:mod:`data_gen.phantoms.slices`).

    python scripts/phantom_slices.py [--out docs/phantoms.png] [--seeds 0 1 2]
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # data_gen from a checkout that is not installed
from data_gen.phantoms.slices import main

if __name__ == "__main__":
    main()
