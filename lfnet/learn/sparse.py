"""Sparse residual inference: a residual network evaluated only where a mask flags pixels (issue 14).

The residual networks of :mod:`lfnet.learn.models` are convolutional: the residual at a pixel depends on the
inputs within a small neighbourhood, the *receptive-field halo*. :func:`sparse_residual` cuts the light field
into ``tile × tile`` spatial tiles (each tile of every view: for :class:`~lfnet.learn.models.AngularEDSR` a spatial
tile of every view is one tile of the angular-remapped image), runs the network only on the tiles the mask
flags, each with its halo of context, and pastes the tile back. Its cost grows with the flagged area, not with the
image, and on the flagged pixels its output equals the dense network's (to float rounding).

Why the halo makes it exact. Every layer pads with zeros (or, for the disparity gradient of
:class:`~lfnet.learn.models.GeometryAwareEDSR`, by replication) at the edge of what it is given. A crop with its own
edge inside the image therefore gets wrong values near that edge, and they spread inwards by one layer's reach per
layer; the halo is the total reach, so the tile in the middle never sees them. Where the crop's edge is the image's
edge the padding is the dense network's own, so crops are shifted inwards rather than cut at the image border, and
they all have the same size (one batch).

How the halo is found (:func:`receptive_halo`): measured, not counted. The output at the centre pixel of a probe
light field is differentiated with respect to every input (all views and channels of the warped light field and the
disparity) of a copy of the network with freshly initialised weights in float64; the halo is the largest view-pixel
distance of an input whose gradient is not zero. This follows any architecture: the angular remap (a 3×3
convolution on the remapped image reaches one *remapped* pixel, i.e. a fraction of a view pixel), the disparity
gradient of the geometry-aware network (one pixel more), 3-D convolutions over views. For the paper's
4 blocks × 8 features on an 8×8 grid it gives 2 view pixels — the 11 convolutions along the longest path reach 11
remapped pixels, ``ceil(11 / 8) = 2`` — and 3 for ``ours`` (tests check both against that count). A network whose
output depends on the whole image (instance normalisation, as in
:class:`~lfnet.learn.models.Srinivasan3D`) has no finite halo; it is then evaluated densely and masked.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

__all__ = ["CROP_PIXELS", "KEEP", "flagged_tiles", "receptive_halo", "sparse_residual"]

KEEP = ("mask", "tile")
#: view pixels per network call when batching crops (all views): calls this small stay in the CPU's caches. On
#: 2 shared cores the paper's 4×8 AngularEDSR on an 8×8 grid took ~30 µs per view pixel for one 20² to two 36²
#: crops per call, 41 µs for a 68² crop and 43 µs for a whole 256² light field (lfnet's passive OpenMP waiting)
CROP_PIXELS = 3000
_HALO_ATTR = "_lfnet_receptive_halo"


def _probe_halo(net: nn.Module, size: int, seed: int) -> int:
    """Largest view-pixel distance from the centre at which an input moves the centre pixel's output (float64)."""
    probe = copy.deepcopy(net).double().eval()
    for m in probe.modules():  # the copy runs without the original's hooks (a counter, a logger …)
        m._forward_hooks.clear()
        m._forward_pre_hooks.clear()
    rows, cols = probe.grid
    with torch.random.fork_rng(devices=[]), torch.enable_grad():
        torch.manual_seed(seed)
        for m in probe.modules():
            if m is not probe and hasattr(m, "reset_parameters"):
                m.reset_parameters()  # fresh random weights: a zeroed output layer must not hide the reach
        warped = torch.rand(1, rows * cols, 3, size, size, dtype=torch.float64, requires_grad=True)
        disparity = (2 * torch.rand(1, 1, size, size, dtype=torch.float64) - 1).requires_grad_(True)
        c = size // 2
        probe(warped, disparity)[..., c, c].sum().backward()
    reach = torch.zeros(size, size, dtype=torch.float64)
    if warped.grad is not None:
        reach += warped.grad.abs().sum(dim=(0, 1, 2))
    if disparity.grad is not None:  # None: the network does not read the disparity
        reach += disparity.grad.abs()[0, 0]
    ys, xs = torch.nonzero(reach, as_tuple=True)
    if ys.numel() == 0:
        return 0
    return int(torch.maximum((ys - c).abs().max(), (xs - c).abs().max()))


def receptive_halo(net: nn.Module, max_size: int = 65, trials: int = 2) -> int | None:
    """The receptive-field halo of a residual network in view pixels, measured by a gradient probe.

    Measured on a copy of ``net`` (random weights, float64; ``net`` itself is untouched), the largest of ``trials``
    probes with different weights; cached on ``net``. See the module docstring.

    Args:
        net: a :class:`~lfnet.learn.models.LightFieldNet` (``forward(warped, disparity)``, a ``grid``).
        max_size: the largest probe size (view pixels) tried; the probe grows from 9 (9, 17, 33, 65) until the
            reach stays inside it. A reach beyond ``max_size // 2`` counts as the whole image (the tiles' crops
            would be several times their size: dense is as cheap).
        trials: probes with different random weights (the maximum is kept).

    Returns:
        The halo ``h``: the residual at ``(y, x)`` depends only on inputs within ``|Δy|, |Δx| ≤ h``; ``None`` when
        the reach extends over every probe (the output depends on the whole image, or on more than
        ``max_size // 2`` pixels around).

    >>> from lfnet.learn.models import AngularEDSR
    >>> receptive_halo(AngularEDSR(grid=(8, 8), n_resblocks=4, n_feats=8))
    2
    """
    if hasattr(net, _HALO_ATTR):
        return getattr(net, _HALO_ATTR)
    size, halo = 9, None
    while size <= max_size and halo is None:
        reach = 0
        for seed in range(trials):
            reach = max(reach, _probe_halo(net, size, seed))
            if reach >= size // 2:  # reaches the probe's border: try a larger probe
                break
        else:
            halo = reach
        size = 2 * size - 1
    setattr(net, _HALO_ATTR, halo)
    return halo


def _check(warped: torch.Tensor, disparity: torch.Tensor | None, mask: torch.Tensor) -> torch.Tensor:
    """The mask as ``[B, V|1, H, W]`` bool; raises naming expected and received shapes."""
    if not isinstance(warped, torch.Tensor) or warped.ndim != 5:
        got = tuple(warped.shape) if isinstance(warped, torch.Tensor) else type(warped).__name__
        raise ValueError(f"warped must be [B, V, 3, H, W]; got shape {got}")
    b, v, _, h, w = warped.shape
    if disparity is not None and tuple(disparity.shape) != (b, 1, h, w):
        raise ValueError(f"disparity must be [B, 1, H, W] = [{b}, 1, {h}, {w}]; got {tuple(disparity.shape)}")
    if mask.dtype != torch.bool:
        raise ValueError(f"mask must be a bool tensor; got {mask.dtype}")
    if mask.ndim == 2 and tuple(mask.shape) == (h, w):
        return mask.view(1, 1, h, w).expand(b, 1, h, w)
    if mask.ndim == 3 and tuple(mask.shape) == (v, h, w):
        return mask.unsqueeze(0).expand(b, v, h, w)
    if mask.ndim == 4 and tuple(mask.shape) == (b, v, h, w):
        return mask
    raise ValueError(f"mask must be [H, W], [V, H, W] or [B, V, H, W] = [{b}, {v}, {h}, {w}]; got {tuple(mask.shape)}")


def flagged_tiles(mask: torch.Tensor, tile: int) -> torch.Tensor:
    """Which ``tile × tile`` tiles hold a flagged pixel in any view: ``[B, ceil(H/tile), ceil(W/tile)]`` bool.

    Args:
        mask: ``[B, V, H, W]`` bool (``V`` may be 1).
        tile: tile side in view pixels (the last row/column of tiles may be smaller).

    >>> m = torch.zeros(1, 1, 5, 5, dtype=torch.bool); m[0, 0, 4, 1] = True
    >>> flagged_tiles(m, 2)[0].int().tolist()
    [[0, 0, 0], [0, 0, 0], [1, 0, 0]]
    """
    b, _, h, w = mask.shape
    ny, nx = -(-h // tile), -(-w // tile)
    any_view = mask.any(dim=1).to(torch.float32)
    padded = torch.nn.functional.pad(any_view, (0, nx * tile - w, 0, ny * tile - h))
    return padded.view(b, ny, tile, nx, tile).amax(dim=(2, 4)) > 0


def _crop_start(t0: int, halo: int, crop: int, n: int) -> int:
    """Start of the crop of side ``crop`` holding the tile starting at ``t0`` with ``halo`` on each side, moved
    inwards at the image border so that its edge is the image's edge there."""
    return min(max(t0 - halo, 0), n - crop)


def _dense(net, warped, disparity, keep_px, tiles, tile) -> torch.Tensor:
    """The dense residual, kept where :func:`sparse_residual` would keep it."""
    b, _, _, h, w = warped.shape
    res = net(warped, disparity)
    if keep_px is None:
        keep_px = tiles.repeat_interleave(tile, 1)[:, :h].repeat_interleave(tile, 2)[:, :, :w].view(b, 1, 1, h, w)
    return res * keep_px.to(res.dtype)


def sparse_residual(
    net: nn.Module,
    warped: torch.Tensor,
    disparity: torch.Tensor | None,
    mask: torch.Tensor,
    tile: int = 32,
    halo: int | None = None,
    keep: str = "mask",
    max_batch: int | None = None,
) -> torch.Tensor:
    """The residual of ``net`` on the flagged pixels only, evaluated on the flagged tiles with their halo.

    Args:
        net: a residual network (``forward(warped, disparity) → residual``, :mod:`lfnet.learn.models`).
        warped: ``[B, V, 3, H, W]`` warped light field.
        disparity: ``[B, 1, H, W]`` reference disparity, or ``None`` for networks that do not read it.
        mask: bool ``[H, W]`` (the same pixels in every view), ``[V, H, W]`` or ``[B, V, H, W]``: where the network
            should act. A tile is evaluated when any view has a flagged pixel in it.
        tile: tile side in view pixels.
        halo: context around each tile in view pixels; ``None``: :func:`receptive_halo` (measured once per
            network). A smaller halo than the network's makes the tile borders inexact.
        keep: ``"mask"``: the residual on the flagged pixels (per view when the mask is per view), 0 elsewhere;
            ``"tile"``: the residual on every pixel of a flagged tile, 0 on the other tiles.
        max_batch: crops per network call; ``None``: as many as fit in :data:`CROP_PIXELS` view pixels (at
            least one).

    Returns:
        ``[B, V, 3, H, W]``: equal to ``net(warped, disparity)`` (to float rounding) where kept, 0 elsewhere.
        A network with no finite halo, or flagged tiles whose crops would cover twice the pixels of the light
        field (tiles not much larger than the halo), is run densely and masked the same way.

    Raises:
        ValueError: for inputs of the wrong shape, a non-bool mask, a bad ``tile``, ``halo`` or ``keep``.
    """
    if keep not in KEEP:
        raise ValueError(f"keep must be one of {KEEP}; got {keep!r}")
    if int(tile) < 1 or (max_batch is not None and int(max_batch) < 1):
        raise ValueError(f"tile and max_batch must be >= 1; got {tile}, {max_batch}")
    mask4 = _check(warped, disparity, mask)
    b, v, c, h, w = warped.shape
    tile = int(tile)
    tiles = flagged_tiles(mask4, tile)  # [B, ny, nx]
    keep_px = mask4.unsqueeze(2) if keep == "mask" else None  # [B, V|1, 1, H, W]
    if halo is None:
        halo = receptive_halo(net)
        if halo is None:  # the output depends on the whole image: no tiling is exact
            return _dense(net, warped, disparity, keep_px, tiles, tile)
    if int(halo) < 0:
        raise ValueError(f"halo must be >= 0 or None; got {halo}")
    halo = int(halo)
    out = warped.new_zeros(b, v, c, h, w)
    todo = torch.nonzero(tiles).tolist()  # [(b, ty, tx)]
    if not todo:
        return out
    ch, cw = min(h, tile + 2 * halo), min(w, tile + 2 * halo)
    if len(todo) * ch * cw >= 2 * b * h * w:  # crops twice the image (tiny tiles): dense is cheaper, as exact
        return _dense(net, warped, disparity, keep_px, tiles, tile)
    per_call = int(max_batch) if max_batch is not None else max(1, CROP_PIXELS // (ch * cw))
    for k in range(0, len(todo), per_call):
        chunk = todo[k : k + per_call]
        starts = [
            (bi, _crop_start(ty * tile, halo, ch, h), _crop_start(tx * tile, halo, cw, w)) for bi, ty, tx in chunk
        ]
        x = torch.stack([warped[bi, :, :, y0 : y0 + ch, x0 : x0 + cw] for bi, y0, x0 in starts])
        d = (
            None
            if disparity is None
            else torch.stack([disparity[bi, :, y0 : y0 + ch, x0 : x0 + cw] for bi, y0, x0 in starts])
        )
        res = net(x, d)
        for (bi, ty, tx), (_, y0, x0), r in zip(chunk, starts, res, strict=True):
            ty0, tx0 = ty * tile, tx * tile
            ty1, tx1 = min(ty0 + tile, h), min(tx0 + tile, w)
            out[bi, :, :, ty0:ty1, tx0:tx1] = r[:, :, ty0 - y0 : ty1 - y0, tx0 - x0 : tx1 - x0]
    if keep_px is not None:
        out = out * keep_px.to(out.dtype)
    return out
