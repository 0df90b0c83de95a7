"""3-D convolutional residual networks over (views, y, x), after Srinivasan et al. 2017 (paper §3.4).

Convention:
    The views become the *depth* axis of a 3-D convolution in view-index order ``i = row·cols + col``: the
    tensor fed to ``Conv3d`` is ``[B, C, V, H, W]``. Neighbours along depth are therefore horizontal
    neighbours in the camera grid, except across the end of a grid row, where view ``(r, cols−1)`` sits next
    to ``(r+1, 0)``. This is the usual price of treating a 4-D light field with 3-D filters and is kept on
    purpose, since it is the architecture the paper compared against; it disappears for single-row grids.
"""

from __future__ import annotations

import torch
from torch import nn

from lfnet.learn.models.blocks import LightFieldNet, conv3d, make_activation

__all__ = ["C3D", "Srinivasan3D"]


def _conv_norm_act_stack(
    in_channels: int, n_layers: int, n_feats: int, kernel: int, norm: str, act: str
) -> nn.Sequential:
    """``n_layers − 1`` × (conv3d → norm → act) then a conv3d to 3 channels (no activation)."""
    if n_layers < 1 or n_feats < 1:
        raise ValueError(f"need n_layers >= 1 and n_feats >= 1; got {n_layers}, {n_feats}")
    layers: list[nn.Module] = []
    ch = in_channels
    for _ in range(n_layers - 1):
        # no conv bias: the normalisation that follows removes a constant shift anyway
        layers.append(conv3d(ch, n_feats, kernel, bias=False))
        if norm == "instance":
            layers.append(nn.InstanceNorm3d(n_feats, affine=True))
        else:
            layers.append(nn.BatchNorm3d(n_feats))
        layers.append(make_activation(act))
        ch = n_feats
    layers.append(conv3d(ch, 3, kernel))
    return nn.Sequential(*layers)


class Srinivasan3D(LightFieldNet):
    """Srinivasan et al.'s occlusion-prediction network: 3×3×3 convs with instance norm and leaky ReLU.

    Input channels: RGB of the warped view plus the reference disparity map (divided by ``disp_scale``)
    broadcast to every view, i.e. 4 channels over ``(V, H, W)``; output: tanh residual.

    Args:
        grid: ``(rows, cols)``.
        n_layers: convolutions in total (the last one maps to RGB).
        n_feats: feature channels of the hidden layers.
        kernel: odd kernel size along views, y and x.
        act: activation name (default leaky ReLU, slope 0.2).
        disp_scale: pixels per grid step that map to 1 in the disparity input.
    """

    uses_disparity = True

    def __init__(
        self,
        grid: tuple[int, int] = (8, 8),
        n_layers: int = 5,
        n_feats: int = 8,
        kernel: int = 3,
        act: str = "leaky_relu",
        disp_scale: float = 1.0,
    ) -> None:
        super().__init__(grid)
        self.disp_scale = float(disp_scale)
        self.net = _conv_norm_act_stack(4, n_layers, n_feats, kernel, "instance", act)

    def forward(self, warped: torch.Tensor, disparity: torch.Tensor | None = None) -> torch.Tensor:
        """``warped [B, V, 3, H, W]``, ``disparity [B, 1, H, W]`` (required) → residual ``[B, V, 3, H, W]``.

        The residual lies in [−1, 1].
        """
        self.check_inputs(warped, disparity)
        b, v, _, h, w = warped.shape
        d = (disparity / self.disp_scale).to(warped.dtype).unsqueeze(2).expand(b, 1, v, h, w)
        x = torch.cat([warped.transpose(1, 2), d], dim=1)  # [B, 4, V, H, W]
        return torch.tanh(self.net(x)).transpose(1, 2)


class C3D(LightFieldNet):
    """A plain 3-D CNN on RGB only: 3×3×3 convs with BatchNorm3d and ELU, tanh residual output.

    Args:
        grid: ``(rows, cols)``.
        n_layers: convolutions in total (the last one maps to RGB).
        n_feats: feature channels of the hidden layers.
        kernel: odd kernel size along views, y and x.
        act: activation name.

    The disparity argument of :meth:`forward` is accepted and ignored.
    """

    def __init__(
        self,
        grid: tuple[int, int] = (8, 8),
        n_layers: int = 4,
        n_feats: int = 128,
        kernel: int = 3,
        act: str = "elu",
    ) -> None:
        super().__init__(grid)
        self.net = _conv_norm_act_stack(3, n_layers, n_feats, kernel, "batch", act)

    def forward(self, warped: torch.Tensor, disparity: torch.Tensor | None = None) -> torch.Tensor:
        """``warped [B, V, 3, H, W]`` → residual ``[B, V, 3, H, W]`` in [−1, 1]."""
        self.check_inputs(warped, disparity)
        return torch.tanh(self.net(warped.transpose(1, 2))).transpose(1, 2)
