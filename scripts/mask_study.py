"""The learned reliability mask against the analytic mask and the oracle (issue 14; docs/results/mask.md): the
study is :mod:`lfnet.evaluation.mask_study`.

    python scripts/mask_study.py --data data/small --runs runs/mask --out runs/mask_study [--families head heart]
"""

from lfnet.evaluation.mask_study import main

if __name__ == "__main__":
    main()
