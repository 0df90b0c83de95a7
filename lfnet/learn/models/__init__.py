"""Residual networks for warped light fields.

All share one signature, ``forward(warped [B, V, 3, H, W], disparity [B, 1, H, W] | None = None)`` →
residual ``[B, V, 3, H, W]`` in [−1, 1], carry their ``grid`` and reject a light field with another view
count. The corrected light field is :func:`apply_residual` ``(warped, residual)`` (defined beside the synthesis that
calls a network, :mod:`lfnet.synthesis.residual`, and re-exported here). Pick one in a config by
``_target_`` (e.g. ``lfnet.learn.models.AngularEDSR``); :func:`load_network` rebuilds a trained one from an
``lfnet-train`` checkpoint.
"""

from lfnet.learn.models.blocks import (
    LightFieldNet,
    MeanShift,
    ResBlock,
    conv2d,
    conv3d,
    make_activation,
)
from lfnet.learn.models.cnn3d import C3D, Srinivasan3D
from lfnet.learn.models.edsr import AngularEDSR, EDSRBody, StackedEDSR
from lfnet.learn.models.identity import Identity
from lfnet.learn.models.io import load_network
from lfnet.learn.models.ours import GeometryAwareEDSR
from lfnet.learn.models.prepare import use_channels_last, zero_last_conv
from lfnet.synthesis.residual import apply_residual

__all__ = [
    "C3D",
    "AngularEDSR",
    "EDSRBody",
    "GeometryAwareEDSR",
    "Identity",
    "LightFieldNet",
    "MeanShift",
    "ResBlock",
    "Srinivasan3D",
    "StackedEDSR",
    "apply_residual",
    "conv2d",
    "conv3d",
    "load_network",
    "make_activation",
    "use_channels_last",
    "zero_last_conv",
]
