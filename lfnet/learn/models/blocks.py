"""Small reusable network blocks and the base class every residual light-field network derives from.

The pieces follow EDSR-PyTorch's ``common.py`` (same-padding conv factory, ``ResBlock`` with ``res_scale``,
``MeanShift``) without its global argument parsing. Activations are chosen by name because Hydra configs
pass strings; the name is resolved when a module is built, never at import time.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from lfnet.lightfield import check_grid, check_lightfield

__all__ = [
    "ACTIVATIONS",
    "LightFieldNet",
    "MeanShift",
    "ResBlock",
    "conv2d",
    "conv3d",
    "make_activation",
]

# name -> constructor; leaky_relu uses slope 0.2 (Srinivasan et al.'s networks and most GAN-era code).
ACTIVATIONS = {
    "relu": lambda: nn.ReLU(inplace=False),
    "elu": lambda: nn.ELU(inplace=False),
    "leaky_relu": lambda: nn.LeakyReLU(0.2, inplace=False),
    "gelu": lambda: nn.GELU(),
}


def make_activation(name: str) -> nn.Module:
    """A fresh activation module by name: ``"relu"``, ``"elu"``, ``"leaky_relu"`` (slope 0.2) or ``"gelu"``.

    A string (not a class) because Hydra passes strings; each call returns a new module.

    Raises:
        ValueError: for an unknown name.

    >>> make_activation("elu")
    ELU(alpha=1.0)
    """
    key = str(name).lower()
    if key not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; expected one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[key]()


def _check_kernel(kernel: int) -> int:
    if kernel < 1 or kernel % 2 == 0:
        raise ValueError(f"kernel size must be a positive odd integer for same padding; got {kernel}")
    return kernel


def conv2d(in_channels: int, out_channels: int, kernel: int = 3, bias: bool = True) -> nn.Conv2d:
    """A 2-D convolution with 'same' zero padding (output ``H × W`` equals input ``H × W``; odd kernels)."""
    k = _check_kernel(kernel)
    return nn.Conv2d(in_channels, out_channels, k, padding=k // 2, bias=bias)


def conv3d(in_channels: int, out_channels: int, kernel: int = 3, bias: bool = True) -> nn.Conv3d:
    """A 3-D convolution with 'same' zero padding over ``(D, H, W)`` (odd kernels)."""
    k = _check_kernel(kernel)
    return nn.Conv3d(in_channels, out_channels, k, padding=k // 2, bias=bias)


class ResBlock(nn.Module):
    """EDSR residual block: ``x + res_scale · conv(act(conv(x)))`` (no batch norm, as in EDSR).

    Args:
        n_feats: channels in and out.
        kernel: odd kernel size.
        act: activation name (see :func:`make_activation`).
        res_scale: scale of the residual branch (EDSR uses 0.1 for its wide models to keep training stable).
    """

    def __init__(self, n_feats: int, kernel: int = 3, act: str = "relu", res_scale: float = 1.0) -> None:
        super().__init__()
        self.body = nn.Sequential(
            conv2d(n_feats, n_feats, kernel), make_activation(act), conv2d(n_feats, n_feats, kernel)
        )
        self.res_scale = float(res_scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: ``[B, n_feats, H, W]`` → same shape."""
        return x + self.res_scale * self.body(x)


class MeanShift(nn.Module):
    """Subtract (``sign=-1``) or add back (``sign=+1``) a per-channel mean, EDSR-style, with fixed buffers.

    ``sign=-1``: ``(x − mean) / std``; ``sign=+1``: ``x · std + mean`` (the exact inverse). The statistics
    are buffers, not frozen parameters, so every *parameter* of a network stays trainable.

    Args:
        mean: per-channel mean; default DIV2K's RGB mean used by EDSR.
        std: per-channel standard deviation.
        sign: ``-1`` or ``+1``.
    """

    def __init__(
        self,
        mean: Sequence[float] = (0.4488, 0.4371, 0.4040),
        std: Sequence[float] = (1.0, 1.0, 1.0),
        sign: int = -1,
    ) -> None:
        super().__init__()
        if sign not in (-1, 1):
            raise ValueError(f"sign must be -1 or +1; got {sign}")
        if len(mean) != len(std):
            raise ValueError(f"mean and std need one value per channel; got {len(mean)} and {len(std)}")
        self.sign = sign
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(-1, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(-1, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: ``[B, C, H, W]`` with ``C = len(mean)``."""
        if x.ndim != 4 or x.shape[1] != self.mean.shape[0]:
            raise ValueError(f"MeanShift expects [B, {self.mean.shape[0]}, H, W]; got shape {tuple(x.shape)}")
        if self.sign < 0:
            return (x - self.mean) / self.std
        return x * self.std + self.mean


class LightFieldNet(nn.Module):
    """Base class of the residual networks: stores the grid and checks inputs.

    Every subclass implements ``forward(warped, disparity=None) -> residual`` with
    ``warped [B, V, 3, H, W]``, ``disparity [B, 1, H, W]`` (pixels per grid step; see DESIGN §3) and a
    residual ``[B, V, 3, H, W]`` in [−1, 1]; combine with :func:`lfnet.synthesis.residual.apply_residual`.

    Args:
        grid: ``(rows, cols)``; ``V`` of every input must equal ``rows * cols``.
    """

    #: whether the network reads the disparity map (then ``forward`` requires it)
    uses_disparity: bool = False

    def __init__(self, grid: tuple[int, int]) -> None:
        super().__init__()
        self.grid = check_grid(grid)

    @property
    def n_views(self) -> int:
        return self.grid[0] * self.grid[1]

    def check_inputs(self, warped: torch.Tensor, disparity: torch.Tensor | None) -> None:
        """Raise ``ValueError`` naming expected and received shapes when the inputs do not fit the network."""
        name = type(self).__name__
        if not isinstance(warped, torch.Tensor) or warped.ndim != 5:
            got = tuple(warped.shape) if isinstance(warped, torch.Tensor) else type(warped).__name__
            raise ValueError(f"{name}: warped must be [B, V, 3, H, W]; got shape {got}")
        b, v, c, h, w = warped.shape
        if v != self.n_views:
            rows, cols = self.grid
            raise ValueError(
                f"{name} was built for a {rows}x{cols} grid: expected V={self.n_views} views, got V={v} "
                f"(warped shape {tuple(warped.shape)})"
            )
        check_lightfield(warped, self.grid, name=f"{name}: warped")
        if c != 3:
            raise ValueError(f"{name}: warped must have 3 (RGB) channels; got shape {tuple(warped.shape)}")
        if disparity is None:
            if self.uses_disparity:
                raise ValueError(f"{name} needs a disparity map [B, 1, H, W] = [{b}, 1, {h}, {w}]; got None")
            return
        if disparity.shape != (b, 1, h, w):
            raise ValueError(
                f"{name}: disparity must be [B, 1, H, W] = [{b}, 1, {h}, {w}]; got {tuple(disparity.shape)}"
            )
