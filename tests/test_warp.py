"""Backward warping: exact shifts, constants, gradients, both backends, and the rendered-plane check."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.lightfield import view_offsets
from lfnet.metrics import psnr
from lfnet.render import render
from lfnet.synthesis.pipeline import synthesise
from lfnet.synthesis.warp import warp_light_field
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

BACKENDS = ["kornia", "numba"]


def smooth_image(h=24, w=20, seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, 4, 4, generator=g)
    return torch.nn.functional.interpolate(coarse, size=(h, w), mode="bicubic", align_corners=True).clamp(0, 1)


@pytest.mark.parametrize("backend", BACKENDS)
def test_single_bright_pixel_moves_by_the_design_formula(backend):
    H, W, d = 15, 17, 2.0
    ref = torch.zeros(1, 3, H, W)
    ref[0, :, 7, 8] = 1.0
    out = warp_light_field(ref, torch.full((1, 1, H, W), d), grid=(3, 5), backend=backend)
    assert out.shape == (1, 15, 3, H, W)
    for v, (dc, dr) in enumerate(view_offsets((3, 5)).tolist()):
        img = out[0, v, 0]
        # novel(x) = ref(x + d·Δ): the bright pixel appears at x_b − d·Δcol, y_b − d·Δrow
        yx = (img == img.max()).nonzero().tolist()
        assert yx == [[7 - int(d * dr), 8 - int(d * dc)]], (v, dc, dr)
        assert float(img.max()) == pytest.approx(1.0, abs=1e-5)
        assert float(img.sum()) == pytest.approx(1.0, abs=1e-4)  # nothing else lit


@pytest.mark.parametrize("backend", BACKENDS)
def test_constant_image_stays_constant(backend):
    ref = torch.full((2, 3, 9, 11), 0.3)
    d = torch.randn(2, 1, 9, 11) * 5
    out = warp_light_field(ref, d, grid=(4, 4), backend=backend)
    torch.testing.assert_close(out, torch.full_like(out, 0.3), atol=1e-6, rtol=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_reference_view_is_unchanged_and_1x1_grid_returns_reference(backend):
    ref = smooth_image()
    d = torch.rand(1, 1, 24, 20) * 3
    out = warp_light_field(ref, d, grid=(5, 3), backend=backend)
    torch.testing.assert_close(out[0, 2 * 3 + 1], ref[0], atol=1e-6, rtol=0)
    one = warp_light_field(ref, d, grid=(1, 1), backend=backend)
    torch.testing.assert_close(one[:, 0], ref, atol=1e-6, rtol=0)


@pytest.mark.parametrize("refine_steps", [0, 2])
def test_numba_zero_shift_and_border_clamp_are_exact_copies(refine_steps):
    # bit-exact, not approximately: data sets compare the warped reference view with the stored one, and a
    # lerp ``a + (b − a)·1`` on the last column is one ulp off under FMA contraction on some CPUs
    g = torch.Generator().manual_seed(3)
    ref = torch.randint(0, 256, (2, 3, 13, 17), generator=g) / 255.0  # 8-bit values, as data sets store
    d = torch.randn(2, 1, 13, 17, generator=g) * 3
    out = warp_light_field(ref, d, grid=(3, 3), backend="numba", refine_steps=refine_steps)
    assert torch.equal(out[:, 4], ref)
    far = warp_light_field(ref, torch.full((2, 1, 13, 17), 100.0), grid=(3, 3), backend="numba")
    assert torch.equal(far[:, 5], ref[:, :, :, -1:].expand_as(ref))  # view right of the ref: clamped to x = W − 1
    assert torch.equal(far[:, 8], ref[:, :, -1:, -1:].expand_as(ref))  # bottom-right corner


@pytest.mark.parametrize("refine_steps", [0, 1, 3])
def test_backends_agree(refine_steps):
    ref = smooth_image(32, 40)
    d = smooth_image(32, 40, seed=1)[:, :1] * 4 - 1  # smooth disparity, both signs
    a = warp_light_field(ref, d, grid=(15, 15), backend="kornia", refine_steps=refine_steps)
    b = warp_light_field(ref, d, grid=(15, 15), backend="numba", refine_steps=refine_steps)
    assert a.shape == (1, 225, 3, 32, 40)
    torch.testing.assert_close(a, b, atol=2e-5, rtol=0)


def test_refinement_finds_the_fixed_point():
    """On a linear disparity ramp the fixed point x_ref = x + d(x_ref)·Δ has a closed form."""
    H, W = 4, 64
    xs = torch.arange(W, dtype=torch.float64)
    a, b = 0.05, 1.0  # d(x) = a·x + b
    ref = xs.view(1, 1, 1, W).expand(1, 3, H, W).clone()  # the image stores its own x coordinate
    d = (a * xs + b).view(1, 1, 1, W).expand(1, 1, H, W).clone()
    out = warp_light_field(ref, d, grid=(1, 3), backend="kornia", refine_steps=30)
    x = xs[10:40]
    dc = 1.0  # view 2 of a 1×3 grid
    x_ref = (x + b * dc) / (1 - a * dc)
    torch.testing.assert_close(out[0, 2, 0, 0, 10:40], x_ref, atol=1e-6, rtol=0)
    single = warp_light_field(ref, d, grid=(1, 3), backend="kornia", refine_steps=0)
    assert (single[0, 2, 0, 0, 10:40] - x_ref).abs().max() > 0.1  # refinement changed the answer


def test_gradients_flow():
    ref = torch.rand(1, 2, 5, 6, dtype=torch.float64, requires_grad=True)
    d = (torch.rand(1, 1, 5, 6, dtype=torch.float64) * 0.8 + 0.1).requires_grad_(True)

    def f(r, disp):
        return warp_light_field(r, disp, grid=(2, 2), backend="kornia", refine_steps=1)

    assert torch.autograd.gradcheck(f, (ref, d), eps=1e-6, atol=1e-5)


def test_bad_input_is_reported():
    with pytest.raises(ValueError, match=r"disparity must be \[B, 1, H, W\]"):
        warp_light_field(torch.rand(1, 3, 4, 4), torch.rand(1, 4, 4))
    with pytest.raises(ValueError, match="grid"):
        warp_light_field(torch.rand(1, 3, 4, 4), torch.rand(1, 1, 4, 4), grid=(0, 8))
    with pytest.raises(ValueError, match="ref must be"):
        warp_light_field(torch.rand(3, 4, 4), torch.rand(1, 1, 4, 4))


def textured_plane_volume(n=64) -> tuple[Volume, TransferFunction]:
    """A thin box whose front face is an opaque textured plane: the texture is extruded along z, so the
    first sample inside the box reads the texture at the hit point whatever the view."""
    yy, xx = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    tex = 0.55 + 0.2 * np.sin(2 * np.pi * 2.5 * xx) * np.cos(2 * np.pi * 1.5 * yy) + 0.1 * np.sin(7 * xx + 3 * yy)
    data = np.repeat(tex[None].astype(np.float32), 4, axis=0)  # D=4 planes
    tf = TransferFunction.from_points([0.0, 0.2, 1.0], [(0, 0, 0, 1), (0.1, 0.2, 0.9, 1), (1.0, 0.8, 0.1, 1)])
    return Volume(data), tf


def test_warped_reference_equals_rendered_views_of_an_opaque_plane():
    vol, tf = textured_plane_volume()
    cam = LightFieldCamera(rows=5, cols=5, baseline=0.01, fov_deg=20.0, width=96, height=96, near=1.5, far=2.5,
                           eye=(0.02, -0.01, 2.0))  # fmt: skip
    res = synthesise(vol, tf, cam, heuristic="two_layer", settings=None, depth_path="zbuffer")
    truth = render(vol, tf, cam, views="all", step=None).rgb
    # the plane's disparity is about 2 px per step: the corner views shift by ~8 px; compare inside
    d = float(res.disparity.mean())
    assert 1.0 < d < 4.0
    crop = (slice(None), slice(None), slice(20, 76), slice(20, 76))
    assert float(psnr(res.lightfield[crop], truth[crop]).min()) > 40.0
