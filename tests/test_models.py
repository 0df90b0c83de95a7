"""Tests of the residual networks in lfnet.learn.models (shapes, gradients, bounds, input checks, sizes)."""

from __future__ import annotations

import pytest
import torch

from lfnet.learn.models import (
    C3D,
    AngularEDSR,
    EDSRBody,
    GeometryAwareEDSR,
    Identity,
    MeanShift,
    Srinivasan3D,
    StackedEDSR,
    apply_residual,
    conv2d,
    make_activation,
)
from lfnet.learn.models.ours import GEOMETRY_CHANNELS, disparity_gradient
from lfnet.lightfield import reference_index

# name -> factory(grid); small widths where the defaults are wide, so every test stays fast
FACTORIES = {
    "angular_edsr": lambda g: AngularEDSR(g),
    "angular_edsr_disp": lambda g: AngularEDSR(g, n_resblocks=2, act="relu", in_extra=1, mean_shift=True),
    "stacked_edsr": lambda g: StackedEDSR(g, n_resblocks=2, n_feats=16),
    "srinivasan3d": lambda g: Srinivasan3D(g),
    "c3d": lambda g: C3D(g, n_feats=16),
    "geometry_edsr": lambda g: GeometryAwareEDSR(g),
    "identity": lambda g: Identity(g),
}
LEARNED = [k for k in FACTORIES if k != "identity"]
GRIDS = [(1, 1), (8, 8), (3, 5)]


@pytest.fixture
def device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def _inputs(grid, h, w, device, batch=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    warped = torch.rand(batch, grid[0] * grid[1], 3, h, w, generator=g).to(device)
    disparity = (2.0 * torch.rand(batch, 1, h, w, generator=g) - 1.0).to(device)
    return warped, disparity


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: f"{g[0]}x{g[1]}")
@pytest.mark.parametrize("name", list(FACTORIES))
def test_output_shape(name, grid, device):
    torch.manual_seed(0)
    net = FACTORIES[name](grid).to(device)
    assert net.grid == grid
    for h, w in [(8, 8), (5, 7)]:  # the 5×7 size: not a multiple of anything
        warped, disparity = _inputs(grid, h, w, device)
        res = net(warped, disparity)
        assert res.shape == warped.shape and res.dtype == warped.dtype
        assert torch.isfinite(res).all()


@pytest.mark.parametrize("name", LEARNED)
def test_gradients_reach_every_parameter(name, device):
    torch.manual_seed(0)
    net = FACTORIES[name]((3, 5)).to(device)
    warped, disparity = _inputs((3, 5), 6, 7, device)
    target = torch.rand_like(warped) - 0.5
    ((net(warped, disparity) - target) ** 2).mean().backward()
    for pname, p in net.named_parameters():
        assert p.grad is not None, pname
        assert torch.isfinite(p.grad).all(), pname
        assert p.grad.abs().max() > 0, pname


@pytest.mark.parametrize("name", LEARNED)
def test_tanh_bounds_residual_for_huge_inputs(name, device):
    torch.manual_seed(0)
    net = FACTORIES[name]((3, 5)).to(device)
    warped, disparity = _inputs((3, 5), 6, 6, device)
    res = net(warped * 1e4, disparity * 1e4)
    assert torch.isfinite(res).all()
    assert res.abs().max() <= 1.0
    assert res.abs().max() > 0.5  # the inputs do reach the output: it saturates


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: f"{g[0]}x{g[1]}")
def test_identity_reproduces_warp_exactly(grid, device):
    net = Identity(grid).to(device)
    warped, _ = _inputs(grid, 5, 6, device)
    res = net(warped)
    assert torch.equal(res, torch.zeros_like(warped))
    assert torch.equal(apply_residual(warped, res), warped)
    # a generic training step works without any trainable weight
    opt = torch.optim.Adam(net.parameters())
    loss = (apply_residual(warped, net(warped)) - warped).pow(2).mean()
    loss.backward()
    opt.step()
    assert loss.item() == 0.0 and sum(p.numel() for p in net.parameters()) == 0


def test_apply_residual_clamps_and_checks():
    warped = torch.tensor([0.2, 0.9, 0.1]).view(1, 1, 3, 1, 1)
    res = torch.tensor([0.5, 0.5, -0.5]).view(1, 1, 3, 1, 1)
    torch.testing.assert_close(apply_residual(warped, res).flatten(), torch.tensor([0.7, 1.0, 0.0]))
    with pytest.raises(ValueError, match="does not match warped shape"):
        apply_residual(warped, res[..., :0])


@pytest.mark.parametrize("name", list(FACTORIES))
def test_grid_mismatch_raises(name, device):
    net = FACTORIES[name]((3, 5)).to(device)
    warped, disparity = _inputs((8, 8), 4, 4, device, batch=1)
    with pytest.raises(ValueError, match=r"3x5 grid: expected V=15 views, got V=64"):
        net(warped, disparity)


@pytest.mark.parametrize("name", list(FACTORIES))
def test_bad_inputs_raise(name):
    net = FACTORIES[name]((2, 2))
    warped, disparity = _inputs((2, 2), 4, 4, "cpu", batch=1)
    with pytest.raises(ValueError, match=r"warped must be \[B, V, 3, H, W\]; got shape \(4, 3, 4, 4\)"):
        net(warped[0], disparity)
    with pytest.raises(ValueError, match=r"3 \(RGB\) channels"):
        net(warped[:, :, :2], disparity)
    with pytest.raises(ValueError, match=r"disparity must be \[B, 1, H, W\] = \[1, 1, 4, 4\]; got \(1, 1, 4, 3\)"):
        net(warped, disparity[..., :3])
    if net.uses_disparity:
        with pytest.raises(ValueError, match="needs a disparity map"):
            net(warped)
    else:
        assert net(warped).shape == warped.shape


def _n_params(m: torch.nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


@pytest.mark.parametrize(("blocks", "feats", "act"), [(4, 8, "elu"), (16, 64, "relu")])
def test_angular_edsr_parameter_count(blocks, feats, act):
    k2, n, c = 9, feats, 3  # 3×3 kernels, n features, RGB in and out; every conv has a bias
    head = c * n * k2 + n
    resblock = 2 * (n * n * k2 + n)
    body_conv = n * n * k2 + n
    tail = n * c * k2 + c
    expected = head + blocks * resblock + body_conv + tail  # 5 699 for 4×8, 1 222 147 for 16×64
    assert _n_params(AngularEDSR((8, 8), n_resblocks=blocks, n_feats=feats, act=act)) == expected
    assert expected == {4: 5699, 16: 1222147}[blocks]
    # the grid does not change a 2-D angular network's size
    assert _n_params(AngularEDSR((3, 5), n_resblocks=blocks, n_feats=feats, act=act)) == expected


def test_other_parameter_counts():
    # extra input channels only widen the head conv: 8 more for GeometryAwareEDSR (8·8·9 weights)
    assert _n_params(GeometryAwareEDSR((8, 8))) == 5699 + len(GEOMETRY_CHANNELS) * 8 * 9
    # Srinivasan3D 5×8: bias-free convs before instance norm (affine: 2n each), biased last conv
    k3, n = 27, 8
    expected = 4 * n * k3 + 3 * n * n * k3 + 4 * 2 * n + n * 3 * k3 + 3
    assert _n_params(Srinivasan3D((8, 8))) == expected == 6763
    # StackedEDSR on 8×8: 192 channels in and out
    assert _n_params(StackedEDSR((8, 8), n_resblocks=0, n_feats=4)) == (192 * 4 * 9 + 4) + (4 * 4 * 9 + 4) + (
        4 * 192 * 9 + 192
    )


def test_geometry_edsr_zero_reference_view(device):
    grid = (3, 5)
    torch.manual_seed(0)
    net = GeometryAwareEDSR(grid).to(device)
    warped, disparity = _inputs(grid, 6, 6, device)
    res = net(warped, disparity)
    r, c = reference_index(grid)
    ref = r * grid[1] + c
    assert torch.equal(res[:, ref], torch.zeros_like(res[:, ref]))
    assert res[:, [i for i in range(15) if i != ref]].abs().min() > 0
    free = GeometryAwareEDSR(grid, zero_reference=False).to(device)
    assert free(warped, disparity)[:, ref].abs().max() > 0


def test_geometry_features_on_a_ramp(device):
    """Disparity d = a·x: ∂d/∂x = a inside, a/2 at the border; cues follow the formulas exactly."""
    a, h, w = 0.25, 4, 6
    disparity = (a * torch.arange(w, dtype=torch.float32, device=device)).expand(1, 1, h, w).contiguous()
    gx, gy = disparity_gradient(disparity)
    torch.testing.assert_close(gx[..., 1:-1], torch.full_like(gx[..., 1:-1], a))
    torch.testing.assert_close(gx[..., 0], torch.full_like(gx[..., 0], a / 2))
    assert torch.equal(gy, torch.zeros_like(gy))

    net = GeometryAwareEDSR((1, 3), disp_scale=2.0, shift_scale=4.0).to(device)
    feats = net.extra_channels(torch.zeros(1, 3, 3, h, w, device=device), disparity)
    assert feats.shape == (1, 3, len(GEOMETRY_CHANNELS), h, w)
    f = dict(zip(GEOMETRY_CHANNELS, feats[0, 2].unbind(0)))  # view 2: Δ = (+1, 0)
    torch.testing.assert_close(f["disparity"], disparity[0, 0] / 2.0)
    torch.testing.assert_close(f["dcol"], torch.ones(h, w, device=device))
    torch.testing.assert_close(f["shift_x"], disparity[0, 0] / 4.0)
    assert torch.equal(f["shift_y"], torch.zeros(h, w, device=device))
    torch.testing.assert_close(f["stretch"][:, 1:-1], torch.full((h, w - 2), a, device=device).tanh())
    f0 = dict(zip(GEOMETRY_CHANNELS, feats[0, 0].unbind(0)))  # view 0: Δ = (−1, 0) compresses
    torch.testing.assert_close(f0["stretch"][:, 1:-1], torch.full((h, w - 2), -a, device=device).tanh())
    torch.testing.assert_close(f0["distortion"], f["distortion"])
    assert torch.equal(feats[0, 1, 3:], torch.zeros_like(feats[0, 1, 3:]))  # the reference view: no warp


def test_blocks():
    x = torch.rand(2, 3, 5, 4)
    sub, add = MeanShift(std=(0.5, 1.0, 2.0), sign=-1), MeanShift(std=(0.5, 1.0, 2.0), sign=1)
    torch.testing.assert_close(sub(x)[:, 2], (x[:, 2] - 0.4040) / 2.0)
    torch.testing.assert_close(add(sub(x)), x)
    assert conv2d(3, 4, 5)(x).shape == (2, 4, 5, 4)
    assert EDSRBody(3, 6, n_resblocks=1, n_feats=4)(x).shape == (2, 6, 5, 4)
    with pytest.raises(ValueError, match="positive odd integer"):
        conv2d(3, 4, 2)
    with pytest.raises(ValueError, match=r"unknown activation 'swish'"):
        make_activation("swish")
    with pytest.raises(ValueError, match=r"in_extra=0 .* or 1"):
        AngularEDSR((2, 2), in_extra=3)
    assert isinstance(make_activation("LEAKY_RELU"), torch.nn.LeakyReLU)


def test_overfit_one_light_field(device):
    """AngularEDSR (authors' size) fits a fixed structured residual on one 3×3×16² light field."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    warped = (0.2 + 0.6 * torch.rand(1, 9, 3, 16, 16, generator=g)).to(device)
    # structured target: pull every view towards the per-pixel mean over views (needs cross-view context)
    target = warped + 0.3 * (warped.mean(dim=1, keepdim=True) - warped)
    net = AngularEDSR((3, 3)).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(200):
        loss = (apply_residual(warped, net(warped)) - target).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])
