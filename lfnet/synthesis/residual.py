"""The learned residual: a network's correction added to the warped light field (the ``cnn`` stage).

The networks live one floor up, in :mod:`lfnet.learn.models`; synthesis only calls the one it is handed
(``synthesise(model=...)``), through the signature they all share: ``model(warped [B, V, 3, H, W], disparity
[B, 1, H, W])`` → a residual of the same shape in [−1, 1]. So this package never imports them.
"""

from __future__ import annotations

import torch

from lfnet.synthesis.recast import write_pixels

__all__ = ["add_residual", "apply_residual"]


def apply_residual(warped: torch.Tensor, residual: torch.Tensor) -> torch.Tensor:
    """The corrected light field ``clamp(warped + residual, 0, 1)``.

    Args:
        warped: ``[B, V, 3, H, W]`` warped light field in [0, 1].
        residual: same shape, in [−1, 1] (a network's output).

    >>> apply_residual(torch.full((1, 1, 3, 1, 1), 0.5), torch.tensor([0.2, 0.9, -0.7]).view(1, 1, 3, 1, 1)).flatten()
    tensor([0.7000, 1.0000, 0.0000])
    """
    if warped.shape != residual.shape:
        raise ValueError(f"residual shape {tuple(residual.shape)} does not match warped shape {tuple(warped.shape)}")
    return (warped + residual).clamp(0.0, 1.0)


def add_residual(
    model: torch.nn.Module,
    warped: torch.Tensor,
    disparity: torch.Tensor,
    device: torch.device,
    flat: torch.Tensor | None = None,
    exact: torch.Tensor | None = None,
) -> torch.Tensor:
    """``model``'s correction of one light field, run on the model's device without gradients.

    Args:
        warped: ``[V, 3, H, W]`` the warped (and re-cast) light field; disparity: ``[1, H, W]`` the reference's.
        device: where the result goes.
        flat, exact: the re-cast pixels (flat indices ``[N]``) and their exact colours ``[N, 3]``: the network
            leaves them alone (``None``: nothing was re-cast).

    Returns:
        ``[V, 3, H, W]`` :func:`apply_residual` ``(warped, model(warped, disparity))`` on ``device``.
    """
    with torch.no_grad():
        model_device = next((p.device for p in model.parameters()), device)
        w = warped[None].to(model_device)
        out = apply_residual(w, model(w, disparity[None].to(model_device)))[0].to(device)
    if exact is not None:  # re-cast pixels are exact: the network leaves them alone
        write_pixels(out, flat, exact)
    return out
