"""Why a trained residual network does or does not beat the warp (:mod:`lfnet.report.residual_diagnostics`): the
statistics of ``lfnet.evaluation.residuals``, a JSON file and a markdown table (docs/results/).

python scripts/residual_diagnostics.py DATA_ROOT CKPT [CKPT ...] [--max-samples N] [--out FILE.json]
"""

from lfnet.report.residual_diagnostics import main

if __name__ == "__main__":
    main()
