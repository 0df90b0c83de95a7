"""Sparse residual inference (issue 14): the measured halo against the counted one, the tiled network against the
dense one on flagged tiles (exact to float rounding), zero elsewhere, and a cost that follows the flagged tiles."""

from __future__ import annotations

import pytest
import torch

from lfnet.learn.models import AngularEDSR, GeometryAwareEDSR, Srinivasan3D, StackedEDSR, use_channels_last
from lfnet.learn.sparse import flagged_tiles, receptive_halo, sparse_residual

TILE = 16


def _paper(grid=(8, 8)):
    return AngularEDSR(grid=grid, n_resblocks=4, n_feats=8, act="elu").eval()


def _ours(grid=(8, 8)):
    return GeometryAwareEDSR(grid=grid, n_resblocks=4, n_feats=8, act="elu").eval()


def _inputs(net, b=2, h=40, w=52, seed=0):
    g = torch.Generator().manual_seed(seed)
    warped = torch.rand(b, net.n_views, 3, h, w, generator=g)
    disparity = 2 * torch.randn(b, 1, h, w, generator=g)
    return warped, disparity


def _mask(net, h=40, w=52, seed=1):
    """A few flagged pixels per view, including the four corners and an edge (crops moved inwards there)."""
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand(net.n_views, h, w, generator=g) > 1 - 3 / (net.n_views * h * w)
    mask[0, 0, 0] = mask[5, h - 1, w - 1] = mask[9, 0, w - 1] = mask[63 % net.n_views, h - 1, 0] = True
    mask[2, 20, 0] = True
    return mask


def _tile_pixels(mask4: torch.Tensor, h: int, w: int) -> torch.Tensor:
    t = flagged_tiles(mask4, TILE)
    return t.repeat_interleave(TILE, 1)[:, :h].repeat_interleave(TILE, 2)[:, :, :w]  # [B, H, W]


@pytest.mark.parametrize(
    ("make", "grid", "want"),
    [
        (_paper, (8, 8), 2),  # 11 convolutions reach 11 remapped pixels: ceil(11 / 8) view pixels
        (_paper, (2, 2), 6),  # ceil(11 / 2)
        (_ours, (8, 8), 3),  # the same, plus the disparity gradient's one pixel
        (_ours, (2, 2), 7),
        (lambda grid: StackedEDSR(grid=grid, n_feats=8), (2, 2), 11),  # no remap: 11 convolutions, 11 pixels
        (lambda grid: AngularEDSR(grid=grid, n_resblocks=1, n_feats=4, kernel=5), (4, 4), 3),  # 5 convs × 2 / 4
    ],
    ids=["paper-8x8", "paper-2x2", "ours-8x8", "ours-2x2", "stacked", "kernel5"],
)
def test_measured_halo_equals_the_counted_reach(make, grid, want):
    net = make(grid)
    state = {k: v.clone() for k, v in net.state_dict().items()}
    assert receptive_halo(net) == want
    assert all(torch.equal(v, net.state_dict()[k]) for k, v in state.items())  # measured on a copy


def test_a_network_that_sees_the_whole_image_has_no_halo():
    assert receptive_halo(Srinivasan3D(grid=(2, 2))) is None  # instance normalisation over (views, y, x)


@pytest.mark.parametrize("make", [_paper, _ours], ids=["AngularEDSR", "ours"])
@pytest.mark.parametrize("keep", ["mask", "tile"])
def test_sparse_equals_dense_on_flagged_tiles_and_is_zero_elsewhere(make, keep):
    torch.manual_seed(0)
    net = make()
    warped, disparity = _inputs(net, h=64, w=80)
    mask = _mask(net, h=64, w=80)
    halo = receptive_halo(net)
    calls = []
    with torch.no_grad():
        dense = net(warped, disparity)
        net.register_forward_hook(lambda mod, args, out: calls.append(tuple(args[0].shape[-2:])))
        sparse = sparse_residual(net, warped, disparity, mask, tile=TILE, keep=keep)
    assert set(calls) == {(TILE + 2 * halo, TILE + 2 * halo)}  # tiled, not the dense shortcut
    b, v, _, h, w = dense.shape
    if keep == "mask":
        kept = mask.view(1, v, 1, h, w).expand_as(dense)
    else:
        kept = _tile_pixels(mask.unsqueeze(0).expand(b, v, h, w), h, w).view(b, 1, 1, h, w).expand_as(dense)
    assert 0 < kept.float().mean() < 0.9
    torch.testing.assert_close(sparse[kept], dense[kept], rtol=0, atol=1e-5)
    assert torch.all(sparse[~kept] == 0)
    assert dense[kept].abs().max() > 0.01  # a real residual was compared, not zeros


def test_a_halo_one_pixel_short_is_inexact():
    """The measured halo is tight: one pixel less and the tile borders go wrong."""
    torch.manual_seed(0)
    net = _ours()
    warped, disparity = _inputs(net, b=1)
    mask = torch.zeros(40, 52, dtype=torch.bool)
    mask[20, 20] = True  # an interior tile: rows and columns 16…31
    with torch.no_grad():
        dense = net(warped, disparity)[..., 16:32, 16:32]
        exact = sparse_residual(net, warped, disparity, mask, tile=TILE, keep="tile")[..., 16:32, 16:32]
        short = sparse_residual(net, warped, disparity, mask, tile=TILE, keep="tile", halo=2)[..., 16:32, 16:32]
    assert (exact - dense).abs().max() <= 1e-5 < (short - dense).abs().max()


def test_cost_follows_the_flagged_tiles():
    """One crop of (tile + 2·halo)² per flagged tile, in batches of max_batch (default: by CROP_PIXELS); none for an
    empty mask."""
    torch.manual_seed(0)
    net = _paper()
    calls = []
    assert receptive_halo(net) == 2  # measured (and cached) first: the probe's own calls are not counted
    net.register_forward_hook(lambda mod, args, out: calls.append(tuple(args[0].shape)))
    warped, disparity = _inputs(net, b=1, h=64, w=64)
    mask = torch.zeros(64, 64, dtype=torch.bool)
    mask[3, 3] = mask[40, 20] = mask[41, 21] = mask[63, 63] = True  # three of the 16 tiles
    with torch.no_grad():
        sparse_residual(net, warped, disparity, mask, tile=TILE, max_batch=2)
        assert calls == [(2, 64, 3, 20, 20), (1, 64, 3, 20, 20)]
        calls.clear()
        sparse_residual(net, warped, disparity, mask, tile=TILE)  # default: CROP_PIXELS // 20² = 7 crops a call
        assert calls == [(3, 64, 3, 20, 20)]
        calls.clear()
        out = sparse_residual(net, warped, disparity, torch.zeros(64, 64, dtype=torch.bool), tile=TILE)
    assert calls == [] and torch.all(out == 0)


def test_batches_mask_shapes_and_channels_last():
    torch.manual_seed(0)
    net = _paper()
    warped, disparity = _inputs(net, b=2)
    mask2 = torch.zeros(40, 52, dtype=torch.bool)
    mask2[10:12, 30:40] = True
    per_lf = torch.zeros(2, 64, 40, 52, dtype=torch.bool)
    per_lf[:, :, 10:12, 30:40] = True
    with torch.no_grad():
        a = sparse_residual(net, warped, disparity, mask2)
        b = sparse_residual(net, warped, disparity, per_lf)
        c = sparse_residual(use_channels_last(_paper().requires_grad_(False)), warped, disparity, mask2)
        torch.testing.assert_close(a, b, rtol=0, atol=0)
        dense = net(warped, disparity)
    torch.testing.assert_close(a[..., 10:12, 30:40], dense[..., 10:12, 30:40], rtol=0, atol=1e-5)
    assert c.shape == a.shape and torch.all(c[..., :10, :] == 0)


def test_a_network_without_a_halo_is_run_densely_and_masked():
    torch.manual_seed(0)
    net = Srinivasan3D(grid=(2, 2)).eval()
    warped, disparity = _inputs(net, b=1, h=24, w=24)
    mask = torch.zeros(24, 24, dtype=torch.bool)
    mask[5, 5] = True
    with torch.no_grad():
        dense = net(warped, disparity)
        out = sparse_residual(net, warped, disparity, mask, tile=8, keep="tile")
    torch.testing.assert_close(out[..., :8, :8], dense[..., :8, :8], rtol=0, atol=0)
    assert torch.all(out[..., 8:, :] == 0) and torch.all(out[..., :, 8:] == 0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mask": torch.zeros(40, 52)}, "bool tensor"),
        ({"mask": torch.zeros(3, 40, 52, dtype=torch.bool)}, r"mask must be \[H, W\], \[V, H, W\]"),
        ({"disparity": torch.zeros(1, 1, 40, 52)}, r"disparity must be \[B, 1, H, W\] = \[2, 1, 40, 52\]"),
        ({"keep": "all"}, "keep must be one of"),
        ({"tile": 0}, "tile and max_batch must be >= 1"),
        ({"halo": -1}, "halo must be >= 0"),
    ],
)
def test_bad_inputs(kwargs, match):
    net = _paper()
    warped, disparity = _inputs(net)
    args = {"warped": warped, "disparity": disparity, "mask": torch.ones(40, 52, dtype=torch.bool), **kwargs}
    with pytest.raises(ValueError, match=match):
        sparse_residual(net, **args)
    with pytest.raises(ValueError, match=r"warped must be \[B, V, 3, H, W\]"):
        sparse_residual(net, warped[0], None, torch.ones(40, 52, dtype=torch.bool))


def test_many_flagged_tiles_take_the_dense_shortcut():
    """When the crops would cover twice the pixels of the light field, one dense call does it (as exactly)."""
    torch.manual_seed(0)
    net = _paper()
    warped, disparity = _inputs(net, b=1)
    receptive_halo(net)
    calls = []
    net.register_forward_hook(lambda mod, args, out: calls.append(tuple(args[0].shape)))
    mask = torch.rand(40, 52) > 0.5
    with torch.no_grad():
        out = sparse_residual(net, warped, disparity, mask, tile=8)  # 35 crops of 12² > 2 × 40·52 pixels
        dense = net(warped, disparity)
    assert calls == [(1, 64, 3, 40, 52)] * 2
    torch.testing.assert_close(out, dense * mask, rtol=0, atol=0)
