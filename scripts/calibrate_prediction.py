"""Fit the predicted error's calibration and the planner's cost model (``lfnet/synthesis/calibration.json``): the
study is :mod:`lfnet.evaluation.calibration_study`.

    python scripts/calibrate_prediction.py [--scenes 20] [--data runs/calibration_data.json] [--refit [--retime N]]
"""

import sys

from lfnet.evaluation.calibration_study import main

if __name__ == "__main__":
    sys.exit(main())
