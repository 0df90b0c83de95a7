"""Preparing a network for training or inference: channels-last convolutions and a zero output layer.

Channels-last memory format is a CPU speed-up and numerically equivalent.

On the CPU, oneDNN runs narrow convolutions (8 features, as in the paper's network) several times faster on
NHWC data: one training step of the 4×8 AngularEDSR on 8 patches of 8×8×32² takes 0.30 s instead of 0.79 s on
2 cores (docs/benchmarks.md). :func:`use_channels_last` converts every ``Conv2d``/``Conv3d`` weight and
converts its input on the way in, so the network code stays layout-agnostic; outputs keep their shape and
values (up to float rounding of a different convolution algorithm).
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["use_channels_last", "zero_last_conv"]

_FLAG = "_lfnet_channels_last"


def _to_channels_last(module: nn.Module, args: tuple) -> tuple:
    x = args[0]
    fmt = torch.channels_last if x.ndim == 4 else torch.channels_last_3d
    return (x.contiguous(memory_format=fmt), *args[1:])


def use_channels_last(net: nn.Module) -> nn.Module:
    """Put every convolution of ``net`` in channels-last format, in place (idempotent); returns ``net``.

    >>> net = use_channels_last(nn.Sequential(nn.Conv2d(3, 8, 3, padding=1)))
    >>> net(torch.rand(1, 3, 5, 5)).is_contiguous(memory_format=torch.channels_last)
    True
    """
    for m in net.modules():
        if isinstance(m, nn.Conv2d | nn.Conv3d) and not getattr(m, _FLAG, False):
            m.to(memory_format=torch.channels_last if isinstance(m, nn.Conv2d) else torch.channels_last_3d)
            m.register_forward_pre_hook(_to_channels_last)
            setattr(m, _FLAG, True)
    return net


def zero_last_conv(net: nn.Module) -> nn.Module:
    """Zero the weights and bias of the last convolution of ``net`` (in module order), in place; returns ``net``.

    For the residual networks here that is the output layer, so the residual starts at exactly 0 (``tanh(0)``)
    and training starts from the warp instead of from a random correction of it.

    Raises:
        ValueError: when ``net`` has no convolution.
    """
    convs = [m for m in net.modules() if isinstance(m, nn.Conv2d | nn.Conv3d)]
    if not convs:
        raise ValueError(f"{type(net).__name__} has no convolution to zero")
    with torch.no_grad():
        convs[-1].weight.zero_()
        if convs[-1].bias is not None:
            convs[-1].bias.zero_()
    return net
