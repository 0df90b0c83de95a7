"""Forwarding module: the documented public name (DESIGN §4) now lives in :mod:`lfnet.synthesis.pipeline`."""

from lfnet.synthesis.pipeline import *  # noqa: F403
from lfnet.synthesis.pipeline import __all__  # noqa: F401
