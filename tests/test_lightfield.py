"""Tests of lfnet.lightfield: angular remapping, mosaics, reference view, offsets and quilts."""

from __future__ import annotations

import pytest
import torch

from lfnet.lightfield import (
    angular_remap,
    angular_unmap,
    check_grid,
    check_lightfield,
    quilt,
    quilt_filename,
    reference_index,
    view_offsets,
    views_to_grid_image,
)


@pytest.fixture
def device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def _coded_lf(grid, h, w, device, batch=None):
    """Light field whose value encodes (view, y, x) as ``100·view + 10·y + x`` (one channel)."""
    v = grid[0] * grid[1]
    view = torch.arange(v, device=device).view(v, 1, 1, 1) * 100.0
    y = torch.arange(h, device=device).view(1, 1, h, 1) * 10.0
    x = torch.arange(w, device=device).view(1, 1, 1, w) * 1.0
    lf = view + y + x
    return lf if batch is None else lf.unsqueeze(0).expand(batch, -1, -1, -1, -1).contiguous()


def test_angular_remap_hand_built_2x3(device):
    lf = _coded_lf((2, 3), 2, 2, device, batch=1)  # [1, 6, 1, 2, 2]
    expected = torch.tensor(
        [
            [0, 100, 200, 1, 101, 201],  # y=0, view row 0: top-left pixel of views 0,1,2 then x=1
            [300, 400, 500, 301, 401, 501],  # y=0, view row 1
            [10, 110, 210, 11, 111, 211],  # y=1, view row 0
            [310, 410, 510, 311, 411, 511],  # y=1, view row 1
        ],
        dtype=torch.float32,
        device=device,
    )
    out = angular_remap(lf, (2, 3))
    assert out.shape == (1, 1, 4, 6)
    torch.testing.assert_close(out[0, 0], expected, rtol=0, atol=0)
    torch.testing.assert_close(angular_unmap(out, (2, 3)), lf, rtol=0, atol=0)


@pytest.mark.parametrize("grid", [(1, 1), (2, 3), (3, 5), (8, 8)])
def test_angular_remap_matches_loop_and_round_trips(grid, device):
    rows, cols = grid
    lf = torch.rand(2, rows * cols, 3, 5, 7, device=device)
    out = angular_remap(lf, grid)
    assert out.shape == (2, 3, rows * 5, cols * 7)
    ref = torch.empty_like(out)
    for r in range(rows):
        for q in range(cols):
            ref[:, :, r::rows, q::cols] = lf[:, r * cols + q]  # out[y*rows+r, x*cols+q] = view (r, q)
    torch.testing.assert_close(out, ref, rtol=0, atol=0)
    torch.testing.assert_close(angular_unmap(out, grid), lf, rtol=0, atol=0)


def test_angular_remap_bad_inputs():
    with pytest.raises(ValueError, match=r"V=6 views but grid 3x3 expects V=9"):
        angular_remap(torch.zeros(1, 6, 3, 4, 4), (3, 3))
    with pytest.raises(ValueError, match=r"5-D tensor \[B, V, C, H, W\]; got shape \(6, 3, 4, 4\)"):
        angular_remap(torch.zeros(6, 3, 4, 4), (2, 3))
    with pytest.raises(ValueError, match=r"10x12 is not a multiple of the grid 3x3"):
        angular_unmap(torch.zeros(1, 3, 10, 12), (3, 3))
    with pytest.raises(ValueError, match=r"4-D tensor"):
        angular_unmap(torch.zeros(3, 9, 9), (3, 3))


@pytest.mark.parametrize("grid", [(0, 3), (2,), (2.5, 3), "ab", None])
def test_check_grid_rejects(grid):
    with pytest.raises(ValueError, match="positive integers"):
        check_grid(grid)


def test_check_lightfield_unbatched():
    assert check_lightfield(torch.zeros(15, 3, 2, 2), (3, 5), batched=False) == (3, 5)
    with pytest.raises(ValueError, match=r"4-D tensor \[V, C, H, W\]"):
        check_lightfield(torch.zeros(1, 15, 3, 2, 2), (3, 5), batched=False)


def test_views_to_grid_image(device):
    lf = _coded_lf((2, 3), 2, 2, device)  # [6, 1, 2, 2]
    img = views_to_grid_image(lf, (2, 3))
    assert img.shape == (1, 4, 6)
    for i in range(6):
        r, q = divmod(i, 3)
        torch.testing.assert_close(img[:, 2 * r : 2 * r + 2, 2 * q : 2 * q + 2], lf[i], rtol=0, atol=0)
    assert img[0, 0, 0] == 0 and img[0, 0, 4] == 200 and img[0, 2, 0] == 300  # row 0 at the top

    padded = views_to_grid_image(lf, (2, 3), pad=1, pad_value=-1.0)
    assert padded.shape == (1, 5, 8)
    assert torch.all(padded[:, 2, :] == -1) and torch.all(padded[:, :, 2] == -1)
    torch.testing.assert_close(padded[:, 3:5, 6:8], lf[5], rtol=0, atol=0)
    with pytest.raises(ValueError, match="V=6 views but grid 2x2 expects V=4"):
        views_to_grid_image(lf, (2, 2))


@pytest.mark.parametrize(("grid", "ref"), [((1, 1), (0, 0)), ((2, 2), (1, 1)), ((3, 5), (1, 2)), ((8, 8), (4, 4))])
def test_reference_index(grid, ref):
    assert reference_index(grid) == ref


def test_view_offsets(device):
    off = view_offsets((3, 5), device=device)
    assert off.shape == (15, 2) and off.dtype == torch.float32
    cols = torch.tensor([-2.0, -1, 0, 1, 2] * 3, device=device)
    rows = torch.tensor([-1.0] * 5 + [0.0] * 5 + [1.0] * 5, device=device)
    torch.testing.assert_close(off, torch.stack([cols, rows], 1), rtol=0, atol=0)
    assert off[1 * 5 + 2].tolist() == [0.0, 0.0]  # the reference view has no offset
    torch.testing.assert_close(view_offsets((1, 2), ref=(0, 0), device=device)[1], off.new_tensor([1.0, 0.0]))
    with pytest.raises(ValueError, match="outside the grid"):
        view_offsets((2, 2), ref=(2, 0))


def test_quilt_bottom_left_first(device):
    lf = _coded_lf((2, 3), 2, 2, device)  # views 0..5
    q = quilt(lf, (2, 3), quilt_cols=3, quilt_rows=2)
    assert q.shape == (1, 4, 6)
    # bottom quilt row (image rows 2..3) holds views 0, 1, 2 left to right; top row views 3, 4, 5
    for k in range(6):
        qr_up, qc = divmod(k, 3)
        y0 = (1 - qr_up) * 2
        torch.testing.assert_close(q[:, y0 : y0 + 2, 2 * qc : 2 * qc + 2], lf[k], rtol=0, atol=0)
    assert q[0, 2, 0] == 0 and q[0, 0, 0] == 300

    tall = quilt(lf, (2, 3), quilt_cols=1, quilt_rows=6)  # one column: view 0 at the very bottom
    assert tall.shape == (1, 12, 2)
    torch.testing.assert_close(tall[:, 10:12], lf[0], rtol=0, atol=0)
    torch.testing.assert_close(tall[:, 0:2], lf[5], rtol=0, atol=0)


def test_quilt_layout_mismatch():
    with pytest.raises(ValueError, match=r"quilt 4x2 holds 8 views but the light field has V=6"):
        quilt(torch.zeros(6, 3, 2, 2), (2, 3), quilt_cols=4, quilt_rows=2)


def test_quilt_filename():
    assert quilt_filename(8, 8, 1.0) == "quilt_qs8x8a1.png"
    assert quilt_filename(5, 9, 0.75) == "quilt_qs5x9a0.75.png"
    assert quilt_filename(8, 6, 16 / 9) == "quilt_qs8x6a1.778.png"
