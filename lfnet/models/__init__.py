"""Forwarding package: the networks now live in :mod:`lfnet.learn.models`. Kept so that the ``_target_``
strings stored in existing checkpoints (``lfnet.models.AngularEDSR`` …) still load."""

from lfnet.learn.models import *  # noqa: F403
from lfnet.learn.models import __all__  # noqa: F401
