"""What the re-cast mask misses: its chosen pixels against the oracle's at one budget (issue 20): the study is
:mod:`lfnet.evaluation.recast_diagnostics`.

    cd scripts && python recast_diagnostics.py [--scenes heart head_4x_baseline] [--budget 0.05]
        [--view-powers 0 0.5 1] [--out FILE.json]
"""

from lfnet.evaluation.recast_diagnostics import main

if __name__ == "__main__":
    main()
