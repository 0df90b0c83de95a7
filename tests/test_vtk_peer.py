"""lfnet's marcher against VTK's fixed-point CPU ray caster (the optional 'peer' renderer).

Skipped when vtk is not installed or no offscreen OpenGL context (EGL or OSMesa) can be created.
Measured agreement (VTK 9.7.2, EGL): this scene ≈ 62 dB per view (31 dB when the displayed 8-bit framebuffer
is read instead of the ray-cast image, 49 dB with VTK's near plane at lfnet's); a 64³ blob at 64² ≈ 69 dB; a 64³
smooth random volume filling its box ≈ 45 dB (54 dB with a transparent border). See lfnet/peer/vtk_renderer.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("vtkmodules", reason="vtk not installed (pip install -e .[peer])")

from lfnet.camera import LightFieldCamera
from lfnet.peer import OffscreenUnavailable, offscreen_backend, psnr, render_vtk
from lfnet.render import render
from lfnet.transfer import TransferFunction

from .conftest import blob_volume

try:
    _WINDOW = offscreen_backend()
except OffscreenUnavailable as exc:  # e.g. a machine without EGL and OSMesa
    pytest.skip(f"no offscreen OpenGL for VTK: {exc}", allow_module_level=True)

# measured 62–63 dB per view; the margin absorbs fixed-point rounding (threads, VTK versions) yet still
# fails the two known mistakes: reading the framebuffer (31 dB) or VTK's near plane at lfnet's (49 dB)
MIN_PSNR = 52.0


def _tf() -> TransferFunction:
    """Two opacity peaks with different colours: the blob's ramp makes a shell and a core."""
    return TransferFunction.from_points(
        [0.0, 0.2, 0.35, 0.5, 0.7, 0.85, 1.0],
        [
            (0, 0, 0, 0),
            (0.9, 0.4, 0.2, 0.0),
            (0.9, 0.4, 0.2, 0.3),
            (0.9, 0.4, 0.2, 0.0),
            (0.3, 0.6, 1.0, 0.0),
            (0.3, 0.6, 1.0, 0.8),
            (0.3, 0.8, 1.0, 0.6),
        ],
    )


def _centroid_x(img: torch.Tensor) -> float:
    m = img.double().sum(0)
    xs = torch.arange(m.shape[1], dtype=torch.float64)
    return float((m * xs[None]).sum() / m.sum())


def test_vtk_agrees_with_lfnet_and_view_order():
    vol = blob_volume(shape=(24, 24, 24), radius=0.25)
    # a 1×3 grid with a large baseline: the blob moves visibly between the views
    cam = LightFieldCamera.looking_at_volume(
        distance=2.2, rows=1, cols=3, baseline=0.15, fov_deg=30.0, width=32, height=32
    )
    tf = _tf()
    ref = render(vol, tf, cam, views="all", early_termination=0.99, preintegrated=False)  # VTK point-samples
    out = render_vtk(vol, tf, cam, views="all", threads=1, warmup=False)

    assert out.rgb.shape == ref.rgb.shape == (3, 3, 32, 32)
    assert out.rgb.dtype == torch.float32
    assert out.views == ref.views == [0, 1, 2]
    assert 0.0 <= float(out.rgb.min()) and float(out.rgb.max()) <= 1.0
    assert float(ref.rgb.amax()) > 0.3  # the blob is really there
    per_view = [psnr(out.rgb[i], ref.rgb[i]) for i in range(3)]
    assert min(per_view) >= MIN_PSNR, per_view
    # view order: the object shifts left in the right-hand view, in both renderers
    for rgb in (ref.rgb, out.rgb):
        cx = [_centroid_x(rgb[i]) for i in range(3)]
        assert cx[0] > cx[1] + 1.0 > cx[2] + 2.0, cx
    # a swapped order would not agree: the views differ far more than the renderers do
    assert psnr(out.rgb[0], ref.rgb[2]) < min(per_view) - 10.0
    assert out.ms_per_view > 0 and out.ms_total >= sum(out.view_ms) * 0.99
    assert out.window == _WINDOW and out.image_source == "raycast" and out.vtk_version


def test_psnr_helper():
    a = np.zeros((3, 4, 4), np.float32)
    assert psnr(a, a) == float("inf")
    assert psnr(a, a + 0.1) == pytest.approx(20.0)
    with pytest.raises(ValueError, match="shapes differ"):
        psnr(a, a[:2])
