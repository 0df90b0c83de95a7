"""Depth layers of a ray cast: each ray's compositing split into up to K segments, each with its own colour,
opacity and depth, so that a semi-transparent ray is not warped by one depth (a volumetric depth image in the
sense of Frey, Sadlo & Ertl 2013, built during the single reference cast).

How a ray is split (inside the marcher's loop, :mod:`lfnet.render.numba_marcher`; the torch backend does the
same in :mod:`lfnet.render.torch_layers`):

1. **Segments by disparity span.** A segment opens at the first sample with opacity and takes every later sample
   while the samples' inverse eye depth stays within ``tolerance_px`` pixels of disparity of the segment's first
   sample *for every view of the grid* (the largest view offset sets the scale: :func:`inverse_depth_tolerance`).
   A surface thinner than that is one segment; a gap of empty space wider than that starts a new one.
2. **At most K.** When a ray would hold K + 1 segments, the adjacent pair whose union costs least is merged
   (Ward's criterion: the product of their visible weights over their sum, times the squared gap of their mean
   inverse depths), so the budget goes where the ray's visible colour is spread in depth.
3. **Faint segments folded.** A segment whose own opacity is below ``min_alpha`` joins its neighbour nearest in
   depth: an opaque ray keeps one layer.

Each segment keeps its colour and opacity **as seen unoccluded** (composited on its own, premultiplied), the
opacity-weighted mean of its samples' inverse depth (its representative depth) and its depth range. Merging is
front-over-back compositing, so it is exact, and compositing a ray's layers front to back reproduces its colour
and opacity (to float rounding). With ``transmittance_floor`` below ``1 − early_termination`` the layers go on
past early termination until the transmittance reaches the floor (what an opaque front hides, for disocclusion);
the ray's own colour, opacity and heuristics still stop at early termination.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from lfnet.camera import LightFieldCamera

__all__ = ["MAX_LAYERS", "LayerSettings", "Layers", "composite_layers", "grid_reach", "inverse_depth_tolerance"]

#: the largest layer budget K
MAX_LAYERS = 8


@dataclass(frozen=True)
class LayerSettings:
    """How a ray is split into depth layers (module docstring).

    Args:
        max_layers: K, the most layers a ray keeps (1–8).
        tolerance_px: the disparity span, in pixels at the grid's largest view offset, one layer may hold.
        transmittance_floor: layers continue past early termination until the transmittance falls to this;
            ``None`` stops them at early termination with the ray (then the layers composite exactly to it).
        min_alpha: layers fainter than this are folded into a neighbour.
        warp: how the layers are warped: ``"splat"`` or ``"backward"`` (:mod:`lfnet.synthesis.layered_warp`).
        merge_px: the splat's slack, in pixels at the largest view offset, for two fragments to be one surface.
    """

    max_layers: int = 4
    tolerance_px: float = 1.0
    transmittance_floor: float | None = None
    min_alpha: float = 1e-3
    warp: str = "splat"
    merge_px: float = 0.0

    def __post_init__(self) -> None:
        k = self.max_layers
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not (1 <= k <= MAX_LAYERS):
            raise ValueError(f"layers must be an integer in [1, {MAX_LAYERS}]; got {k!r}")
        if not (math.isfinite(self.tolerance_px) and self.tolerance_px > 0):
            raise ValueError(f"layer tolerance_px must be a positive number of pixels; got {self.tolerance_px}")
        f = self.transmittance_floor
        if f is not None and not (0.0 <= f < 1.0):
            raise ValueError(f"transmittance_floor must be in [0, 1) or None; got {f}")
        if not (0.0 <= self.min_alpha < 1.0):
            raise ValueError(f"layer min_alpha must be in [0, 1); got {self.min_alpha}")
        if self.warp not in ("splat", "backward"):
            raise ValueError(f"layer warp must be 'splat' or 'backward'; got {self.warp!r}")
        if not (math.isfinite(self.merge_px) and self.merge_px >= 0):
            raise ValueError(f"layer merge_px must be a non-negative number of pixels; got {self.merge_px}")

    def stop_opacity(self, termination: float) -> float:
        """The accumulated opacity at which the layers stop (``termination`` unless a floor is set)."""
        if self.transmittance_floor is None:
            return termination
        return max(termination, 1.0 - self.transmittance_floor)


def grid_reach(camera: LightFieldCamera) -> float:
    """The largest view offset from the reference, in grid steps (a disparity of ``p / reach`` per grid step moves
    a point ``p`` pixels in the farthest view)."""
    rows, cols = camera.grid
    r0, c0 = camera.reference_index
    return math.hypot(max(r0, rows - 1 - r0), max(c0, cols - 1 - c0))


def inverse_depth_tolerance(camera: LightFieldCamera, tolerance_px: float) -> float:
    """The gap of inverse eye depth ``|1/z₁ − 1/z₂|`` that moves two points ``tolerance_px`` pixels apart in the
    view farthest from the reference (disparity is ``B·W/(2·tan(θ/2))·(1/z − 1/Z₀)`` per grid step,
    :mod:`lfnet.synthesis.disparity`). A zero baseline or a one-view grid: ``inf`` (one layer is exact)."""
    px_per_invz = camera.baseline * camera.width / (2.0 * camera.tan_half_fov_x) * grid_reach(camera)
    return math.inf if px_per_invz <= 0.0 else tolerance_px / px_per_invz


@dataclass
class Layers:
    """The depth layers of rendered views, front to back (``[V, K, ...]``; unused slots have zero opacity).

    Attributes:
        colour: ``[V, K, 3, H, W]`` premultiplied colour of each layer composited on its own.
        alpha: ``[V, K, 1, H, W]`` each layer's own opacity.
        depth: ``[V, K, 1, H, W]`` representative eye depth (opacity-weighted mean of 1/z, inverted); ``+inf`` in
            unused slots.
        near, far: ``[V, K, 1, H, W]`` eye depths of the layer's first and last sample with opacity (``+inf``
            unused).
        count: ``[V, 1, H, W]`` int, layers used per pixel (0 where the ray met nothing).
    """

    colour: torch.Tensor
    alpha: torch.Tensor
    depth: torch.Tensor
    near: torch.Tensor
    far: torch.Tensor
    count: torch.Tensor

    @property
    def max_layers(self) -> int:
        return self.alpha.shape[1]

    def view(self, k: int) -> Layers:
        """The layers of the ``k``-th rendered view alone (``V = 1``)."""
        return Layers(*(getattr(self, f)[k : k + 1] for f in ("colour", "alpha", "depth", "near", "far", "count")))

    def to(self, device) -> Layers:
        return Layers(*(getattr(self, f).to(device) for f in ("colour", "alpha", "depth", "near", "far", "count")))

    @classmethod
    def from_segments(cls, seg: np.ndarray, count: np.ndarray, V: int, H: int, W: int) -> Layers:
        """From the marcher's per-ray segment table ``seg [V·H·W, K + 1, 8]`` (fields: r, g, b, α, visible weight,
        Σ local weight·1/z, near, far; the last slot is the merge's spare, empty at the end) and ``count [V·H·W]``."""
        K = seg.shape[1] - 1
        seg = seg[:, :K]
        used = np.arange(K)[None, :] < count[:, None]  # [N, K]
        a = np.where(used, seg[..., 3], 0.0)
        invz = np.where(used & (a > 0), seg[..., 5] / np.where(a > 0, a, 1.0), 0.0)
        depth = np.where(used & (invz > 0), 1.0 / np.where(invz > 0, invz, 1.0), np.inf)

        def planes(x, c):  # [N, K, c] → [V, K, c, H, W]
            return torch.from_numpy(
                np.ascontiguousarray(x.reshape(V, H, W, K, c).transpose(0, 3, 4, 1, 2), dtype=np.float32)
            )

        colour = np.where(used[..., None], seg[..., :3], 0.0)
        inf = np.float32(np.inf)
        return cls(
            colour=planes(colour, 3),
            alpha=planes(a[..., None], 1),
            depth=planes(depth[..., None], 1),
            near=planes(np.where(used, seg[..., 6], inf)[..., None], 1),
            far=planes(np.where(used, seg[..., 7], inf)[..., None], 1),
            count=torch.from_numpy(count.astype(np.int64).reshape(V, 1, H, W)),
        )


def composite_layers(colour: torch.Tensor, alpha: torch.Tensor, background=(0.0, 0.0, 0.0)) -> torch.Tensor:
    """Front-to-back compositing over ``background`` of layers ``colour [..., K, 3, H, W]`` (premultiplied) and
    ``alpha [..., K, 1, H, W]`` → ``[..., 3, H, W]`` clamped to [0, 1]."""
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[..., :1, :, :, :]), 1.0 - alpha], dim=-4), dim=-4)
    out = (trans[..., :-1, :, :, :] * colour).sum(dim=-4)
    bg = torch.as_tensor(background, dtype=colour.dtype, device=colour.device).reshape(3, 1, 1)
    return (out + trans[..., -1, :, :, :] * bg).clamp(0.0, 1.0)
