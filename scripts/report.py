"""Build the evaluation report (same as ``lfnet-report``): ``python scripts/report.py eval.dir=DIR [out=DIR]``."""

from lfnet.cli.report import main

if __name__ == "__main__":
    main()
