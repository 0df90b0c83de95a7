"""The no-CNN baseline: a residual network that predicts nothing."""

from __future__ import annotations

import torch
from torch import nn

from lfnet.learn.models.blocks import LightFieldNet

__all__ = ["Identity"]


class Identity(LightFieldNet):
    """Returns a zero residual, so ``apply_residual(warped, Identity(grid)(warped)) == warped`` exactly.

    It holds one zero-size parameter and adds ``dummy.sum()`` (exactly 0) to its output. That way
    ``torch.optim.Adam(model.parameters())`` can be built without "empty parameter list", and a loss
    computed from its output still has a graph, so ``loss.backward()`` in a generic training step is a
    harmless no-op instead of an error. No optimiser is ever required: nothing is learned.

    Args:
        grid: ``(rows, cols)``.
    """

    def __init__(self, grid: tuple[int, int] = (8, 8)) -> None:
        super().__init__(grid)
        self.dummy = nn.Parameter(torch.zeros(0))

    def forward(self, warped: torch.Tensor, disparity: torch.Tensor | None = None) -> torch.Tensor:
        """``warped [B, V, 3, H, W]`` → zeros of the same shape (the disparity is ignored)."""
        self.check_inputs(warped, disparity)
        return torch.zeros_like(warped) + self.dummy.sum().to(warped.dtype)
