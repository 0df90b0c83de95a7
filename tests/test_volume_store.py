"""Compact volumes (issue #31): 16-bit levels built slab by slab, memory-mapped ``.npy`` files, the gradient computed
at the sample, and the same pictures as the float32 volume with its stored gradient."""

from __future__ import annotations

import numba
import numpy as np
import pytest
import torch

from lfnet.camera import LightFieldCamera
from lfnet.io.intensity import IntensityMapping
from lfnet.io.store import build_store, integer_percentiles
from lfnet.render import RenderSettings, Shading, render
from lfnet.render._kernels import trilinear
from lfnet.render.prepare import brick_ranges
from lfnet.render.shading import gradient_at, gradient_volume
from lfnet.render.volume_kernels import level_brick_ranges
from lfnet.transfer import TransferFunction
from lfnet.volume import load_volume


def ct_like(n=20, seed=0) -> np.ndarray:
    """int16 HU: air, a soft-tissue ball in a bone shell, noise, and bone touching two faces of the box."""
    rng = np.random.default_rng(seed)
    z, y, x = np.meshgrid(*[np.arange(n)] * 3, indexing="ij")
    r = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 2) ** 2) / (0.4 * n)
    hu = np.where(r < 1, 40.0, -1000.0)
    hu[(r >= 0.8) & (r < 1)] = 900.0
    hu[:, :3, :] = 1200.0  # a bone plate at the border: the gradient's one-sided differences are seen
    return (hu + rng.normal(0, 30, hu.shape)).astype(np.int16)


def test_ct_window_store_is_the_float_mapping_exactly():
    raw = ct_like()
    store = build_store(raw, -1024.0, 3071.0)
    t = IntensityMapping.ct()(raw)
    assert store.exact and store.q.dtype == np.uint16 and store.nbytes == raw.size * 2
    np.testing.assert_array_equal(store.floats(), t)
    np.testing.assert_array_equal(store.histogram(64), np.histogram(t, bins=64, range=(0.0, 1.0))[0])
    assert store.value_range() == (float(t.min()), float(t.max()))


def test_generic_store_is_within_half_a_level_and_downsampling_averages_blocks():
    raw = ct_like()
    store = build_store(raw, -100.25, 2000.5)  # not an integer window: 65535 levels
    t = IntensityMapping("percentile", -100.25, 2000.5)(raw)
    assert not store.exact
    assert float(np.abs(store.floats() - t).max()) <= 0.5 / 65535 + 1e-7
    half = build_store(raw, -1024.0, 3071.0, downsample=2)
    expect = IntensityMapping.ct()(raw).reshape(10, 2, 10, 2, 10, 2).mean(axis=(1, 3, 5))
    assert half.shape == (10, 10, 10)
    assert float(np.abs(half.floats() - expect).max()) <= 0.5 / 65535 + 1e-7


def test_integer_percentiles_are_numpys():
    raw = ct_like(16)
    got = integer_percentiles(raw, (0.5, 99.5))
    np.testing.assert_allclose(got, np.percentile(raw.astype(np.float64), [0.5, 99.5]), rtol=1e-12)
    assert integer_percentiles(raw.astype(np.float32), (1, 99)) is None  # floats: not counted


def test_npy_is_memory_mapped_and_marched_without_a_float_copy(tmp_path):
    raw = ct_like()
    np.save(tmp_path / "ct.npy", raw)
    from lfnet.volume import _read_npy

    assert isinstance(_read_npy(tmp_path / "ct.npy")[0], np.memmap)
    vol = load_volume(tmp_path / "ct.npy", compact=True)
    assert vol.compact and vol.store.exact and vol.device == torch.device("cpu") and vol.to("cpu").compact
    assert vol.meta["modality"] == "CT"
    tf = TransferFunction.preset("ct_bone")
    render(vol, tf, LightFieldCamera.looking_at_volume(distance=1.9, rows=1, cols=1, width=8, height=8),
           settings=RenderSettings(shading=Shading()))  # fmt: skip
    assert "data" not in vol.__dict__  # the levels were marched; no float32 copy was made
    from lfnet.render.prepare import prepare_record

    record = prepare_record(vol)  # timings.json["prepare"]
    assert {"load", "brick_ranges", "tables_occupancy", "shading_tables"} <= set(record["stages_ms"])
    assert record["voxels"] == "uint16 levels" and record["voxel_bytes"] == raw.size * 2 and record["peak_bytes"] > 0
    dense = load_volume(tmp_path / "ct.npy", compact=False)
    torch.testing.assert_close(vol.data, dense.data, rtol=0, atol=0)  # built on request: the same intensities
    assert vol.value_range() == dense.value_range()
    with pytest.raises(ValueError, match=r"volume\.compact must be"):
        load_volume(tmp_path / "ct.npy", compact="sometimes")


def test_level_brick_ranges_are_brick_ranges():
    raw = ct_like(21)
    store = build_store(raw, -1024.0, 3071.0)
    for brick, reach in ((8, (0, 0, 0)), (4, (1, 2, 1))):
        lo, hi = level_brick_ranges(store.q, store.scale, brick, reach)
        elo, ehi = brick_ranges(torch.from_numpy(store.floats()), brick, reach)
        np.testing.assert_allclose(lo, elo.numpy(), atol=1e-7, rtol=0)
        np.testing.assert_allclose(hi, ehi.numpy(), atol=1e-7, rtol=0)


@numba.njit(cache=True)
def _gradients_at(vol, pts, sobel, gs):
    out = np.empty((pts.shape[0], 3))
    for i in range(pts.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = gradient_at(vol, pts[i, 0], pts[i, 1], pts[i, 2], sobel, gs)
    return out


@numba.njit(cache=True)
def _read_volume(g, pts):
    out = np.empty((pts.shape[0], 3))
    for i in range(pts.shape[0]):
        for c in range(3):
            out[i, c] = trilinear(g[c], pts[i, 0], pts[i, 1], pts[i, 2])
    return out


@pytest.mark.parametrize("kind", ["central", "sobel"])
def test_gradient_at_the_sample_is_the_gradient_volume_read_there(kind):
    rng = np.random.default_rng(1)
    store = build_store(ct_like(9), -1024.0, 3071.0)
    D, H, W = store.shape
    pts = np.stack([rng.uniform(0, W - 1, 400), rng.uniform(0, H - 1, 400), rng.uniform(0, D - 1, 400)], axis=1)
    pts[:4] = [[0, 0, 0], [W - 1, H - 1, D - 1], [W - 1, 0, 3.5], [2.5, H - 1, 0]]  # corners and faces
    world = (0.3, 0.2, 0.1)  # voxel size (z, y, x)
    expect = _read_volume(gradient_volume(torch.from_numpy(store.floats()), world, kind), pts)
    gs = store.scale / np.array(world[::-1])
    got = _gradients_at(store.q, pts, kind == "sobel", gs)
    np.testing.assert_allclose(got, expect, atol=2e-6 * np.abs(expect).max(), rtol=0)


@pytest.mark.parametrize("shading", [None, Shading()], ids=["unlit", "lit"])
def test_compact_volume_renders_the_float32_picture(tmp_path, shading):
    np.save(tmp_path / "ct.npy", ct_like(24))
    compact, dense = (load_volume(tmp_path / "ct.npy", compact=c) for c in (True, False))
    tf = TransferFunction.preset("ct_bone")
    cam = LightFieldCamera.looking_at_volume(distance=1.9, rows=2, cols=2, width=20, height=20)
    s = RenderSettings(shading=shading)
    a = render(dense, tf, cam, settings=s, heuristics=("two_layer",))
    b = render(compact, tf, cam, settings=s, heuristics=("two_layer",))
    torch.testing.assert_close(b.rgb, a.rgb, atol=1e-5, rtol=0)  # (the gradient in float64 at the sample)
    torch.testing.assert_close(b.alpha, a.alpha, atol=1e-6, rtol=0)
    torch.testing.assert_close(b.depth["two_layer"], a.depth["two_layer"], atol=1e-6, rtol=0)
    c = render(compact, tf, cam, settings=s, backend="torch")  # the torch marcher on the levels agrees as before
    d = render(dense, tf, cam, settings=s, backend="torch")
    torch.testing.assert_close(c.rgb, d.rgb, atol=5e-5, rtol=0)  # float32 sampling (as tests/test_render.py)


def test_a_volume_that_does_not_fit_is_refused_before_reading_naming_the_knob(tmp_path, monkeypatch):
    from lfnet.io import memory
    from lfnet.stability import cost

    np.save(tmp_path / "ct.npy", ct_like(24))
    monkeypatch.setattr(memory, "available_memory", lambda: 20_000)  # 24³ levels are 27.6 kB: over 80 % of 20 kB
    with pytest.raises(cost.ResourceLimitError) as err:
        load_volume(tmp_path / "ct.npy", compact=True)
    line = str(err.value)
    assert "\n" not in line and "24×24×24 volume needs about 27.6 kB" in line
    assert line.endswith("lower it with volume.downsample=2 (8× fewer voxels)")
    vol = load_volume(tmp_path / "ct.npy", downsample=2)  # the knob: 12³ levels fit
    assert vol.compact and vol.shape == (12, 12, 12) and vol.spacing == (2.0, 2.0, 2.0)


def test_the_estimate_counts_a_compact_volume_as_its_levels(tmp_path):
    from lfnet.stability.cost import PROCESS_BYTES, estimate_synthesis

    np.save(tmp_path / "ct.npy", ct_like(24))
    cam = LightFieldCamera.looking_at_volume(distance=1.9, rows=2, cols=2, width=8, height=8)
    s = RenderSettings(shading=Shading())
    compact, dense = (load_volume(tmp_path / "ct.npy", compact=c) for c in (True, False))
    est = {b.name: b for b in estimate_synthesis(compact, cam, s).buffers}
    assert est["process"].bytes == PROCESS_BYTES
    tables = est["volume tables"].bytes - 2 * 24**3
    assert est["volume tables"].knob.startswith("volume.downsample=2")
    assert {b.name: b for b in estimate_synthesis(dense, cam, s).buffers}["volume tables"].bytes == 64 * 24**3 + tables


def test_padding_is_zero_and_counted_as_zero():
    raw = ct_like(12)
    pad = np.zeros(raw.shape, bool)
    pad[:, :, :4] = True
    store = build_store(raw, -1024.0, 3071.0, padding=pad)
    t = IntensityMapping.ct()(raw, padding=pad)
    np.testing.assert_array_equal(store.floats(), t)
    np.testing.assert_array_equal(store.histogram(32), np.histogram(t, bins=32, range=(0.0, 1.0))[0])


def test_a_reoriented_view_is_stored_as_the_array_it_shows():
    raw = ct_like(12)[:, :10]
    view = np.flip(np.transpose(raw, (2, 0, 1)), axis=1)  # as a header's axis order and flips leave a memory map
    t = IntensityMapping.ct()(view)
    np.testing.assert_array_equal(build_store(view, -1024.0, 3071.0).floats(), t)
    half = build_store(view, -1024.0, 3071.0, downsample=2)
    expect = t[:, :, :10].reshape(6, 2, 6, 2, 5, 2).mean(axis=(1, 3, 5))
    assert float(np.abs(half.floats() - expect).max()) <= 0.5 / 65535 + 1e-7


def _is_mapped(a) -> bool:
    while a is not None:
        if isinstance(a, np.memmap):
            return True
        a = getattr(a, "base", None)
    return False


@pytest.mark.parametrize("detached", [False, True])
def test_uncompressed_nrrd_and_metaimage_are_mapped_and_read_as_before(tmp_path, detached):
    import nrrd

    from lfnet.volume import _nrrd_mapped, _read_metaimage

    raw = ct_like(10)[:, :8]
    path = tmp_path / ("v.nhdr" if detached else "v.nrrd")
    header = {"encoding": "raw", "space": "left-posterior-superior", "space directions": np.diag([1.0, 2.0, 1.5])}
    nrrd.write(str(path), raw, header, detached_header=detached)
    mapped, _ = _nrrd_mapped(path)
    assert _is_mapped(mapped)
    np.testing.assert_array_equal(mapped, nrrd.read(str(path))[0])
    compact, dense = (load_volume(path, compact=c) for c in (True, False))
    np.testing.assert_array_equal(compact.store.floats(), dense.data.numpy())
    (tmp_path / "m.raw").write_bytes(np.ascontiguousarray(raw).tobytes())
    (tmp_path / "m.mhd").write_text("NDims = 3\nDimSize = 10 8 10\nElementType = MET_SHORT\n"
                                     "ElementSpacing = 1 1 1\nElementDataFile = m.raw\n")  # fmt: skip
    assert _is_mapped(_read_metaimage(tmp_path / "m.mhd")[0])
    compact, dense = (load_volume(tmp_path / "m.mhd", compact=c) for c in (True, False))
    np.testing.assert_array_equal(compact.store.floats(), dense.data.numpy())
