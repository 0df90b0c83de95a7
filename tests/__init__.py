# lfnet before anything imports torch (this package is imported before tests/conftest.py, whose imports ruff sorts):
# it sets passive OpenMP waiting, which torch's thread pool reads when it loads. With spinning OpenMP threads, torch's
# and numba's pools take the two cores from each other, and a training step can take twice as long.
import lfnet  # noqa: F401
