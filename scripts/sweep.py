"""Run the speed/accuracy sweep alone (same as ``lfnet-eval sweep=true`` without a data set).

python scripts/sweep.py out=outputs/sweep                # the default sweep (a few minutes on 2 cores)
python scripts/sweep.py speed_accuracy=fast out=/tmp/sweep          # a smoke run
python scripts/sweep.py '+speed_accuracy.checkpoints={4x8:runs/a/last.ckpt}'   # score a trained CNN too
"""

import sys

from lfnet.cli.evaluate import evaluate_cmd
from lfnet.config.hydra import run

if __name__ == "__main__":
    run(evaluate_cmd, "eval", ["data.root=null", "sweep=true", *sys.argv[1:]])
