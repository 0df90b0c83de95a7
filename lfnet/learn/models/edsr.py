"""EDSR-style residual networks for warped light fields (paper §3.4).

:class:`AngularEDSR` is the paper's network: EDSR (Lim et al. 2017) without the upsampler, with a tanh output,
applied to the angular-remapped light field (Wang et al.) so that 3×3 filters see the same pixel in the
neighbouring views. :class:`StackedEDSR` runs the same body on the views stacked as channels, for comparison.

Sizes: the authors' network is 4 residual blocks × 8 features with ELU
(``AngularEDSR(n_resblocks=4, n_feats=8, act="elu")``, 5 699 parameters); the EDSR baseline is 16 × 64 with
ReLU (``AngularEDSR(n_resblocks=16, n_feats=64, act="relu")``, 1 222 147 parameters without its upsampler).
"""

from __future__ import annotations

import torch
from torch import nn

from lfnet.learn.models.blocks import LightFieldNet, MeanShift, ResBlock, conv2d
from lfnet.lightfield import angular_remap, angular_unmap

__all__ = ["AngularEDSR", "EDSRBody", "StackedEDSR"]


class EDSRBody(nn.Module):
    """EDSR without upsampling: head conv → ``n_resblocks`` ResBlocks → body conv → global skip → tail conv.

    Parameters (kernel ``k``, ``n = n_feats``, biases included):
    ``(in·n·k² + n) + n_resblocks · 2(n²k² + n) + (n²k² + n) + (n·out·k² + out)``.

    Args:
        in_channels: input channels.
        out_channels: output channels (no output activation here).
        n_resblocks: number of :class:`~lfnet.learn.models.blocks.ResBlock`.
        n_feats: feature channels.
        kernel: odd kernel size.
        act: activation name.
        res_scale: residual scaling inside the blocks.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        n_resblocks: int = 4,
        n_feats: int = 8,
        kernel: int = 3,
        act: str = "elu",
        res_scale: float = 1.0,
    ) -> None:
        super().__init__()
        if n_resblocks < 0 or n_feats < 1:
            raise ValueError(f"need n_resblocks >= 0 and n_feats >= 1; got {n_resblocks}, {n_feats}")
        self.head = conv2d(in_channels, n_feats, kernel)
        blocks = [ResBlock(n_feats, kernel, act, res_scale) for _ in range(n_resblocks)]
        self.body = nn.Sequential(*blocks, conv2d(n_feats, n_feats, kernel))
        self.tail = conv2d(n_feats, out_channels, kernel)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: ``[B, in_channels, H, W]`` → ``[B, out_channels, H, W]``, any ``H, W``."""
        h = self.head(x)
        return self.tail(h + self.body(h))


class AngularEDSR(LightFieldNet):
    """The paper's residual network: angular remap → EDSR body → tanh → un-map.

    Args:
        grid: ``(rows, cols)`` of the light field.
        n_resblocks: residual blocks (authors: 4; EDSR baseline: 16).
        n_feats: feature channels (authors: 8; EDSR baseline: 64).
        act: activation name (authors: ``"elu"``; EDSR: ``"relu"``).
        res_scale: residual scaling inside the blocks.
        mean_shift: subtract EDSR's RGB mean from the input colours first.
        in_extra: extra input channels per view. For this class 0 (the paper: colour only) or 1 (the
            disparity map divided by ``disp_scale``, the same for every view); subclasses may define more
            by overriding :meth:`extra_channels`.
        kernel: odd kernel size.
        disp_scale: pixels per grid step that map to 1 in the disparity input.

    Convention:
        The remapped image interleaves views pixel by pixel (see :func:`lfnet.lightfield.angular_remap`), so
        the network's spatial size is ``rows·H × cols·W``; any ``H, W`` and grid work.
    """

    def __init__(
        self,
        grid: tuple[int, int] = (8, 8),
        n_resblocks: int = 4,
        n_feats: int = 8,
        act: str = "elu",
        res_scale: float = 1.0,
        mean_shift: bool = False,
        in_extra: int = 0,
        kernel: int = 3,
        disp_scale: float = 1.0,
    ) -> None:
        super().__init__(grid)
        self.in_extra = self._check_extra(int(in_extra))
        self.uses_disparity = self.in_extra > 0
        self.disp_scale = float(disp_scale)
        self.sub_mean = MeanShift(sign=-1) if mean_shift else None
        self.body = EDSRBody(3 + self.in_extra, 3, n_resblocks, n_feats, kernel, act, res_scale)

    def _check_extra(self, in_extra: int) -> int:
        if in_extra not in (0, 1):
            raise ValueError(
                f"AngularEDSR supports in_extra=0 (colour only) or 1 (disparity); got {in_extra}. "
                "Subclass and override extra_channels for more."
            )
        return in_extra

    def extra_channels(self, warped: torch.Tensor, disparity: torch.Tensor | None) -> torch.Tensor | None:
        """Per-view extra inputs ``[B, V, in_extra, H, W]`` (``None`` when ``in_extra == 0``)."""
        if self.in_extra == 0:
            return None
        b, v, _, h, w = warped.shape
        return (disparity / self.disp_scale).unsqueeze(1).expand(b, v, 1, h, w)

    def forward(self, warped: torch.Tensor, disparity: torch.Tensor | None = None) -> torch.Tensor:
        """Residual for a warped light field.

        Args:
            warped: ``[B, V, 3, H, W]`` in [0, 1].
            disparity: ``[B, 1, H, W]`` reference disparity (required when ``in_extra > 0``).

        Returns:
            ``[B, V, 3, H, W]`` residual in [−1, 1].
        """
        self.check_inputs(warped, disparity)
        x = angular_remap(warped, self.grid)
        if self.sub_mean is not None:
            x = self.sub_mean(x)
        extra = self.extra_channels(warped, disparity)
        if extra is not None:
            x = torch.cat([x, angular_remap(extra.to(x.dtype), self.grid)], dim=1)
        return angular_unmap(torch.tanh(self.body(x)), self.grid)


class StackedEDSR(LightFieldNet):
    """The EDSR body on the views stacked as channels: ``V·3`` (+1 disparity) in, ``V·3`` out, tanh.

    Every filter sees all views at once (unlike :class:`AngularEDSR`'s nearest-view neighbourhoods), at the
    price of a head and tail that grow with ``V``.

    Args:
        grid: ``(rows, cols)``.
        n_resblocks: residual blocks.
        n_feats: feature channels (default 64: 8 would squeeze 192 input channels of an 8×8 grid).
        act: activation name.
        res_scale: residual scaling inside the blocks.
        mean_shift: subtract EDSR's RGB mean from every view first.
        in_extra: 0 or 1 (the disparity map divided by ``disp_scale`` as one more channel).
        kernel: odd kernel size.
        disp_scale: pixels per grid step that map to 1 in the disparity input.

    Convention:
        Channel ``3·i + c`` is colour ``c`` of view ``i`` (view-index order ``i = row·cols + col``).
    """

    def __init__(
        self,
        grid: tuple[int, int] = (8, 8),
        n_resblocks: int = 4,
        n_feats: int = 64,
        act: str = "elu",
        res_scale: float = 1.0,
        mean_shift: bool = False,
        in_extra: int = 0,
        kernel: int = 3,
        disp_scale: float = 1.0,
    ) -> None:
        # AngularEDSR's arguments and set-up again, not inherited: the input layout differs (views stacked as
        # channels), and Hydra configs and checkpoints name each class's own arguments and defaults (n_feats)
        super().__init__(grid)
        if in_extra not in (0, 1):
            raise ValueError(f"StackedEDSR supports in_extra=0 or 1 (disparity); got {in_extra}")
        self.in_extra = int(in_extra)
        self.uses_disparity = self.in_extra > 0
        self.disp_scale = float(disp_scale)
        self.sub_mean = MeanShift(sign=-1) if mean_shift else None
        v3 = 3 * self.n_views
        self.body = EDSRBody(v3 + self.in_extra, v3, n_resblocks, n_feats, kernel, act, res_scale)

    def forward(self, warped: torch.Tensor, disparity: torch.Tensor | None = None) -> torch.Tensor:
        """``warped [B, V, 3, H, W]`` (and ``disparity [B, 1, H, W]``) → residual ``[B, V, 3, H, W]``.

        The residual lies in [−1, 1].
        """
        self.check_inputs(warped, disparity)
        b, v, c, h, w = warped.shape
        x = warped
        if self.sub_mean is not None:
            x = self.sub_mean(x.reshape(b * v, c, h, w)).reshape(b, v, c, h, w)
        x = x.reshape(b, v * c, h, w)
        if self.in_extra:
            x = torch.cat([x, (disparity / self.disp_scale).to(x.dtype)], dim=1)
        return torch.tanh(self.body(x)).reshape(b, v, c, h, w)
