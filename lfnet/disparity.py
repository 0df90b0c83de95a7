"""Forwarding module: the documented public name (DESIGN §4) now lives in :mod:`lfnet.synthesis.disparity`."""

from lfnet.synthesis.disparity import *  # noqa: F403
from lfnet.synthesis.disparity import __all__  # noqa: F401
