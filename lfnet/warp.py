"""Forwarding module: the documented public name (DESIGN §4) now lives in :mod:`lfnet.synthesis.warp`."""

from lfnet.synthesis.warp import *  # noqa: F403
from lfnet.synthesis.warp import __all__  # noqa: F401
