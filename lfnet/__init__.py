"""lfnet: light fields of volume data by ray-casting one view, depth heuristics and backward warping."""

import os as _os

# torch and the numba kernels each keep an OpenMP thread pool; with the default (active) wait policy the
# idle pool spins and steals the cores from the other one — measured 104 ms vs 29 ms per 256² view on
# 2 cores. Passive waiting costs microseconds per parallel region. Set before torch/numba load libgomp.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
