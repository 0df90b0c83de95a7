"""Our variant: an angular EDSR told *where* warping fails, from geometry rather than appearance.

Why this design. The paper's CNN sees only warped colours. On one volume with one transfer function it can
learn what a crack or a stretched border looks like there; on widely varying volumes and transfer functions
the appearance of a warp error changes with every sample, and the MSE-optimal answer of a colour-only
network drifts to a zero residual — the collapse the paper reports. Yet *where* the backward warp goes wrong
is fixed by geometry alone, the same for every transfer function:

- the shift the warp applied at a pixel is ``s = d·Δ`` (Δ = (Δcol, Δrow), the view's offset from the
  reference, d the disparity in pixels per grid step); errors grow with ``|s|``;
- the warp ``x ↦ x + d(x)·Δ`` has Jacobian determinant ``1 + Δ·∇d``. Where ``Δ·∇d < 0`` the view samples a
  shrinking patch of the reference (stretching, and at ``≤ −1`` a fold: the disoccluded cracks and ghosts at
  depth edges); where it is ``> 0`` the view skips reference pixels. ``|Δ|·|∇d|`` measures distortion in any
  direction — the brief's "disparity gradient times view offset";
- the reference view itself is ray-cast, so its correct residual is exactly zero.

:class:`GeometryAwareEDSR` is :class:`~lfnet.learn.models.edsr.AngularEDSR` with these cues as extra per-view
input channels (see :meth:`GeometryAwareEDSR.extra_channels`) and, by default, its residual forced to zero
on the reference view. It costs 576 parameters more than the authors' 4×8 network and keeps its 3×3
nearest-view receptive field, so the comparison with the paper's network isolates the inputs.
A U-Net on the remapped image was the alternative considered; it enlarges the receptive field but does
not address the missing information, which is what the collapse points to.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from lfnet.learn.models.edsr import AngularEDSR
from lfnet.lightfield import reference_index, view_offsets

__all__ = ["GEOMETRY_CHANNELS", "GeometryAwareEDSR", "disparity_gradient"]

#: names of the extra per-view input channels, in order
GEOMETRY_CHANNELS = (
    "disparity",  # d / disp_scale
    "dcol",  # Δcol / max|Δ| over the grid: which view this is
    "drow",  # Δrow / max|Δ|
    "shift_x",  # Δcol·d / shift_scale: horizontal shift the warp applied, pixels
    "shift_y",  # Δrow·d / shift_scale
    "shift_norm",  # |Δ|·|d| / shift_scale
    "stretch",  # tanh(Δ·∇d): Jacobian determinant − 1 of the warp (signed)
    "distortion",  # tanh(|Δ|·|∇d|)
)


def disparity_gradient(disparity: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Central differences ``(∂d/∂x, ∂d/∂y)`` of a disparity map, one-sided at the border.

    Args:
        disparity: ``[B, 1, H, W]`` (any ``H, W ≥ 1``; a 1-pixel axis has zero derivative).

    Returns:
        Two ``[B, 1, H, W]`` tensors, in disparity units per pixel.
    """
    # replicate padding makes the border difference one-sided (halved), never a jump to zero
    p = F.pad(disparity, (1, 1, 1, 1), mode="replicate")
    gx = 0.5 * (p[..., 1:-1, 2:] - p[..., 1:-1, :-2])
    gy = 0.5 * (p[..., 2:, 1:-1] - p[..., :-2, 1:-1])
    return gx, gy


class GeometryAwareEDSR(AngularEDSR):
    """AngularEDSR whose input also carries the warp's geometry (see the module docstring).

    Args:
        grid: ``(rows, cols)``.
        n_resblocks: residual blocks.
        n_feats: feature channels.
        act: activation name.
        res_scale: residual scaling inside the blocks.
        mean_shift: subtract EDSR's RGB mean from the input colours first.
        kernel: odd kernel size.
        disp_scale: disparity (pixels per grid step) that maps to 1 in the ``disparity`` channel.
        shift_scale: warp shift (pixels) that maps to 1 in the ``shift_*`` channels.
        zero_reference: force the residual of the reference view to 0 (it is ray-cast, hence exact). On a
            1×1 grid the whole residual is then zero.

    Convention:
        Offsets ``Δ = (col − c_ref, row − r_ref)`` as in :func:`lfnet.lightfield.view_offsets`; the warp
        samples the reference at ``(x + d·Δcol, y + d·Δrow)`` (DESIGN §3).
    """

    def __init__(
        self,
        grid: tuple[int, int] = (8, 8),
        n_resblocks: int = 4,
        n_feats: int = 8,
        act: str = "elu",
        res_scale: float = 1.0,
        mean_shift: bool = False,
        kernel: int = 3,
        disp_scale: float = 2.0,
        shift_scale: float = 8.0,
        zero_reference: bool = True,
    ) -> None:
        # the parent's arguments spelled out (in_extra fixed by the cues, other defaults): configs name them
        super().__init__(
            grid, n_resblocks, n_feats, act, res_scale, mean_shift, len(GEOMETRY_CHANNELS), kernel, disp_scale
        )
        if shift_scale <= 0 or disp_scale <= 0:
            raise ValueError(f"disp_scale and shift_scale must be positive; got {disp_scale}, {shift_scale}")
        self.shift_scale = float(shift_scale)
        self.zero_reference = bool(zero_reference)
        offsets = view_offsets(self.grid)  # [V, 2] (Δcol, Δrow)
        self.register_buffer("offsets", offsets, persistent=False)
        r, c = reference_index(self.grid)
        keep = torch.ones(self.n_views)
        keep[r * self.grid[1] + c] = 0.0
        self.register_buffer("keep", keep.view(1, -1, 1, 1, 1), persistent=False)

    def _check_extra(self, in_extra: int) -> int:
        if in_extra != len(GEOMETRY_CHANNELS):
            raise ValueError(f"GeometryAwareEDSR has {len(GEOMETRY_CHANNELS)} extra channels; got {in_extra}")
        return in_extra

    def extra_channels(self, warped: torch.Tensor, disparity: torch.Tensor | None) -> torch.Tensor:
        """The geometry cues ``[B, V, 8, H, W]`` in the order of :data:`GEOMETRY_CHANNELS`."""
        b, v, _, h, w = warped.shape
        d = disparity.to(warped.dtype)  # [B, 1, H, W]
        gx, gy = disparity_gradient(d)
        off = self.offsets.to(warped.dtype)
        dc = off[:, 0].view(1, v, 1, 1, 1)  # Δcol per view
        dr = off[:, 1].view(1, v, 1, 1, 1)  # Δrow per view
        extent = max(1.0, float(off.abs().max()))
        dn = torch.sqrt(dc**2 + dr**2)  # |Δ|
        d5, gx5, gy5 = d.unsqueeze(1), gx.unsqueeze(1), gy.unsqueeze(1)  # [B, 1, 1, H, W]
        ones = torch.ones_like(d5)
        feats = [
            (d5 / self.disp_scale).expand(b, v, 1, h, w),
            (dc / extent) * ones.expand(b, v, 1, h, w),
            (dr / extent) * ones.expand(b, v, 1, h, w),
            dc * d5 / self.shift_scale,
            dr * d5 / self.shift_scale,
            dn * d5.abs() / self.shift_scale,
            torch.tanh(dc * gx5 + dr * gy5),
            torch.tanh(dn * torch.sqrt(gx5**2 + gy5**2 + 1e-12)),  # eps: finite grad at 0
        ]
        return torch.cat([f.expand(b, v, 1, h, w) for f in feats], dim=2)

    def forward(self, warped: torch.Tensor, disparity: torch.Tensor | None = None) -> torch.Tensor:
        """``warped [B, V, 3, H, W]``, ``disparity [B, 1, H, W]`` (required) → residual ``[B, V, 3, H, W]``.

        The residual lies in [−1, 1].
        """
        residual = super().forward(warped, disparity)
        if self.zero_reference:
            residual = residual * self.keep.to(residual.dtype)
        return residual
