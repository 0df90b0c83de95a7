"""OME-Zarr pyramids (issue #37): read as ome-zarr-py and ngff-zarr write them (OME-NGFF 0.4 / Zarr v2, 0.5 / Zarr
v3), written by lfnet-convert, the level and region a camera's views need, the bad inputs refused in one line."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import zarr

from lfnet.config.hydra import compose
from lfnet.io.lod import choose_level, view_region, world_frame
from lfnet.io.memory import ResourceLimitError
from lfnet.io.ome_zarr import open_pyramid, parse_bytes, write_ome_zarr
from lfnet.volume import load_volume

TINY_CAMERA = ["camera.width=24", "camera.height=20", "camera.rows=3", "camera.cols=3"]


def _ct(shape=(20, 33, 41), seed=0) -> np.ndarray:
    """int16 HU-like voxels: a sphere of 'bone' in 'soft tissue' in air (read through the fixed CT window)."""
    rng = np.random.default_rng(seed)
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape), indexing="ij")
    r = np.sqrt(x**2 + y**2 + z**2)
    out = np.where(r < 0.9, 40.0, -1000.0) + np.where((r > 0.6) & (r < 0.8), 900.0, 0.0)
    return (out + rng.normal(0, 20, shape)).astype(np.int16)


def _omezarr_py(path: Path, data: np.ndarray, v04: bool = False) -> Path:
    from ome_zarr.format import FormatV04, FormatV05
    from ome_zarr.io import parse_url
    from ome_zarr.writer import write_image

    fmt = FormatV04() if v04 else FormatV05()
    store = parse_url(str(path), mode="w", fmt=fmt).store
    root = zarr.group(store=store, zarr_format=2 if v04 else 3)
    write_image(data, group=root, axes="zyx", fmt=fmt, scale_factors=(2, 4))
    return path


def _ngff_zarr(path: Path, data: np.ndarray, version: str) -> Path:
    import ngff_zarr as nz

    img = nz.to_ngff_image(data, dims=["z", "y", "x"], scale={"z": 2.5, "y": 0.7, "x": 0.7},
                           translation={"z": 1.0, "y": -3.0, "x": 0.0})  # fmt: skip
    ms = nz.to_multiscales(img, scale_factors=[2, 4], method=nz.Methods.ITKWASM_BIN_SHRINK)
    nz.to_ngff_zarr(str(path), ms, version=version)
    return path


def _plain(path: Path, levels: list[np.ndarray], axes=("z", "y", "x"), scales=None, v3: bool = True,
           compressors="auto") -> Path:  # fmt: skip
    """A minimal OME-Zarr written with zarr alone (datasets named freely, any dtype and axes)."""
    root = zarr.open_group(str(path), mode="w", zarr_format=3 if v3 else 2)
    datasets = []
    for k, a in enumerate(levels):
        name = f"level_{k}"
        root.create_array(name, data=a, chunks=tuple(min(8, n) for n in a.shape), compressors=compressors)
        sc = scales[k] if scales else [1.0] * (len(axes) - 3) + [2.0**k] * 3
        datasets.append({"path": name, "coordinateTransformations": [{"type": "scale", "scale": sc}]})
    ms = {"axes": [{"name": a} for a in axes], "datasets": datasets}
    if v3:
        root.attrs["ome"] = {"version": "0.5", "multiscales": [ms]}
    else:
        root.attrs["multiscales"] = [{"version": "0.4", **ms}]
    return path


# ------------------------------------------------------------------------------------------------ reading
@pytest.mark.parametrize("v04", [False, True], ids=["0.5", "0.4"])
def test_ome_zarr_py_pyramid_reads_level_by_level(tmp_path, v04):
    """ome-zarr-py's default pyramid halves y and x and keeps z (33 → 16 → 8: scale 2.0625); level 0 is the array
    itself, read through the same CT window as the .npy of the same voxels."""
    data = _ct()
    path = _omezarr_py(tmp_path / "img.zarr", data, v04)
    pyr = open_pyramid(path)
    assert pyr.version == ("0.4" if v04 else "0.5")
    assert [lv.path for lv in pyr.levels] == ["s0", "s1", "s2"]
    assert [lv.shape for lv in pyr.levels] == [(20, 33, 41), (20, 16, 20), (20, 8, 10)]
    assert pyr.levels[1].spacing == pytest.approx((1.0, 33 / 16, 41 / 20))
    np.save(tmp_path / "img.npy", data)
    ref = load_volume(tmp_path / "img.npy", intensity="ct")
    vol = load_volume(path, level=0, intensity="ct")
    assert vol.shape == ref.shape and vol.spacing == ref.spacing and vol.extent == ref.extent
    torch.testing.assert_close(vol.data, ref.data, rtol=0, atol=0)
    assert vol.centre == (0.0, 0.0, 0.0) and vol.meta["pyramid"]["level"] == 0
    coarse = load_volume(path, level=2, intensity="ct")
    assert coarse.shape == (20, 8, 10) and coarse.spacing == pytest.approx((1.0, 33 / 8, 41 / 10))
    assert coarse.unit_distance == pytest.approx(vol.unit_distance)  # the opacity unit is level 0's
    assert coarse.world_scale == pytest.approx(vol.world_scale)


@pytest.mark.parametrize("version", ["0.4", "0.5"])
def test_ngff_zarr_pyramid_keeps_its_anisotropic_spacing_and_placement(tmp_path, version):
    """ngff-zarr names its levels scale0/image, …; scale and translation give each level's spacing and where its
    box sits: every level's box lies inside level 0's, centred on it within half a voxel of that level."""
    data = _ct((24, 32, 40))
    path = _ngff_zarr(tmp_path / "img.ome.zarr", data, version)
    pyr = open_pyramid(path)
    assert [lv.path for lv in pyr.levels] == ["scale0/image", "scale1/image", "scale2/image"]
    assert pyr.levels[0].spacing == (2.5, 0.7, 0.7) and pyr.levels[0].origin == (1.0, -3.0, 0.0)
    assert pyr.levels[2].spacing == pytest.approx((10.0, 2.8, 2.8))
    v0 = load_volume(path, level=0, intensity="ct")
    assert v0.spacing == (2.5, 0.7, 0.7) and v0.extent == pytest.approx((1.0, 21.7 / 57.5, 27.3 / 57.5))
    for k in (1, 2):
        vk = load_volume(path, level=k, intensity="ct")
        for c, e, e0, s in zip(vk.centre, vk.extent, v0.extent, vk.voxel_size_world):
            assert abs(c) <= s / 2 + 1e-9 and abs(c) + e / 2 <= e0 / 2 + 1e-9


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "int16", "float32"])
def test_every_supported_voxel_type_reads_back_exactly(tmp_path, dtype):
    rng = np.random.default_rng(1)
    a = (rng.random((6, 7, 8)) * 200).astype(dtype)
    pyr = open_pyramid(_plain(tmp_path / "t.zarr", [a, a[::2, ::2, ::2].copy()]))
    assert pyr.levels[0].dtype == np.dtype(dtype)
    np.testing.assert_array_equal(pyr.read(0), a)
    np.testing.assert_array_equal(pyr.read(0, [(1, 5), (2, 7), (0, 3)]), a[1:5, 2:7, 0:3])
    np.save(tmp_path / "t.npy", a)  # through load_volume: the same intensities as the .npy of the same voxels
    ref = load_volume(tmp_path / "t.npy", intensity="ct")
    torch.testing.assert_close(load_volume(tmp_path / "t.zarr", level=0, intensity="ct").data, ref.data, rtol=0, atol=0)


def test_a_5d_image_gives_its_first_time_point_and_channel_with_a_note(tmp_path):
    a = np.stack([_ct((8, 9, 10), seed=s) for s in range(2)])[None]  # [t=1, c=2, z, y, x]
    path = _plain(tmp_path / "tczyx.zarr", [a], axes=("t", "c", "z", "y", "x"), scales=[[1, 1, 2.0, 1.0, 1.0]])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        vol = load_volume(path, level=0, intensity="ct")
    assert any("first channel of 2" in str(w.message) for w in caught)
    np.save(tmp_path / "c0.npy", a[0, 0])
    torch.testing.assert_close(vol.data, load_volume(tmp_path / "c0.npy", intensity="ct").data, rtol=0, atol=0)
    assert vol.spacing == (2.0, 1.0, 1.0)


def test_the_cache_serves_a_region_read_twice(tmp_path):
    a = _ct((16, 16, 16))
    pyr = open_pyramid(_plain(tmp_path / "c.zarr", [a]))
    first = pyr.read(0, [(0, 9), (0, 9), (0, 9)])
    read = pyr.cache.bytes_read
    again = pyr.read(0, [(0, 9), (0, 9), (0, 9)])
    np.testing.assert_array_equal(first, again)
    assert pyr.cache.bytes_read == read and pyr.cache.hits == 8  # 2×2×2 chunks of 8³, each decoded once
    small = open_pyramid(tmp_path / "c.zarr", cache_bytes=1024)  # a read over a quarter of the cache: one call
    np.testing.assert_array_equal(small.read(0, [(1, 15), (0, 16), (3, 9)]), a[1:15, :, 3:9])
    assert small.cache.bytes_read == 16**3 * 2 and small.cache.used == 0  # the chunks it spans, none kept


def test_parse_bytes():
    assert parse_bytes("2GB") == 2_000_000_000 and parse_bytes("512MiB") == 512 << 20 and parse_bytes(None) is None
    with pytest.raises(ValueError, match="memory_budget"):
        parse_bytes("lots")


# ------------------------------------------------------------------------------------------------ bad input
def test_bad_pyramids_are_refused_in_one_line(tmp_path):
    a = _ct((8, 8, 8))
    zarr.open_group(str(tmp_path / "plain.zarr"), mode="w").create_array("x", data=a)
    with pytest.raises(ValueError, match="not an OME-Zarr image") as info:
        load_volume(tmp_path / "plain.zarr")
    assert "\n" not in str(info.value)
    (tmp_path / "empty.zarr").mkdir()
    with pytest.raises(ValueError, match="not an OME-Zarr image"):
        load_volume(tmp_path / "empty.zarr")
    missing = _plain(tmp_path / "missing.zarr", [a, a[::2, ::2, ::2].copy()])
    shutil.rmtree(missing / "level_1")
    with pytest.raises(ValueError, match="'level_1' is listed in the multiscales but missing"):
        load_volume(missing)
    with pytest.raises(ValueError, match="not monotone"):
        load_volume(_plain(tmp_path / "up.zarr", [a[::2, ::2, ::2].copy(), a], scales=[[2.0] * 3, [1.0] * 3]))
    with pytest.raises(ValueError, match="voxel type int64 is not supported"):
        load_volume(_plain(tmp_path / "i64.zarr", [a.astype(np.int64)]))
    codec = _plain(tmp_path / "codec.zarr", [a])
    meta = json.loads((codec / "level_0" / "zarr.json").read_text())
    meta["codecs"].append({"name": "no_such_codec", "configuration": {}})
    (codec / "level_0" / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="cannot open the level"):
        load_volume(codec)
    corrupt = _plain(tmp_path / "corrupt.zarr", [a])  # a chunk that does not decode: named, in one line
    next(f for f in sorted((corrupt / "level_0" / "c").rglob("*")) if f.is_file()).write_bytes(b"not zstd" * 8)
    with pytest.raises(ValueError, match=r"level_0: cannot read chunk \(0, 0, 0\)") as info:
        load_volume(corrupt)
    assert "\n" not in str(info.value)
    good = _plain(tmp_path / "good.zarr", [a, a[::2, ::2, ::2].copy()])
    with pytest.raises(ResourceLimitError, match="smaller than the coarsest level"):
        load_volume(good, memory_budget=100)
    with pytest.raises(ValueError, match=r"volume.level=5, but the pyramid has levels 0-1"):
        load_volume(good, level=5)
    with pytest.raises(ValueError, match="applies to OME-Zarr pyramids only"):
        np.save(tmp_path / "a.npy", a)
        load_volume(tmp_path / "a.npy", level=1)


# ------------------------------------------------------------------------------------------------ writing
def test_write_ome_zarr_streams_2x_mean_levels_into_sharded_v3(tmp_path):
    data = _ct((40, 36, 70))
    out = write_ome_zarr(data, tmp_path / "w.ome.zarr", chunk=16, slab_bytes=1)  # (slabs of the fewest planes)
    pyr = open_pyramid(out)
    assert pyr.version == "0.5" and [lv.shape for lv in pyr.levels] == [
        (40, 36, 70),
        (20, 18, 35),
        (10, 9, 17),
        (5, 4, 8),
    ]  # (down to one chunk)
    np.testing.assert_array_equal(pyr.read(0), data)
    f = data.astype(np.float64)
    mean1 = f.reshape(20, 2, 18, 2, 35, 2).mean(axis=(1, 3, 5))
    np.testing.assert_array_equal(pyr.read(1), np.rint(mean1).astype(np.int16))
    mean2 = mean1[:, :, :34].reshape(10, 2, 9, 2, 17, 2).mean(axis=(1, 3, 5))
    np.testing.assert_array_equal(pyr.read(2), np.rint(mean2).astype(np.int16))
    assert pyr.levels[1].spacing == (2.0, 2.0, 2.0) and pyr.levels[1].origin == (0.5, 0.5, 0.5)
    arr = zarr.open_array(str(out / "s0"), mode="r")
    assert arr.chunks == (16, 16, 16) and arr.shards is not None
    whole = write_ome_zarr(data, tmp_path / "big_slabs.ome.zarr", chunk=16)  # one slab: the same levels
    np.testing.assert_array_equal(open_pyramid(whole).read(2), pyr.read(2))


def test_write_ome_zarr_keeps_a_file_s_intensities_and_spacing(tmp_path):
    import nibabel as nib

    data = _ct((12, 14, 16))
    nib.save(nib.Nifti1Image(data.transpose(2, 1, 0), np.diag([0.8, 0.9, 1.5, 1.0])), tmp_path / "ct.nii.gz")
    src = load_volume(tmp_path / "ct.nii.gz", intensity="ct")
    out = write_ome_zarr(src, tmp_path / "ct.ome.zarr")
    back = load_volume(out, level=0, intensity="ct")
    assert back.spacing == pytest.approx(src.spacing)
    torch.testing.assert_close(back.data, src.data, rtol=0, atol=0)  # HU in, HU out: the same window
    assert int(open_pyramid(out).read(0).min()) < -900  # raw HU, not [0, 1]


def test_write_refuses_an_existing_folder_and_leaves_nothing_half_written(tmp_path):
    data = _ct((16, 16, 16))
    out = write_ome_zarr(data, tmp_path / "o.ome.zarr")
    with pytest.raises(FileExistsError, match="overwrite=true"):
        write_ome_zarr(data, out)
    write_ome_zarr(data[::-1].copy(), out, overwrite=True)
    np.testing.assert_array_equal(open_pyramid(out).read(0), data[::-1])

    class Failing:  # a source whose second slab cannot be read
        shape, ndim, dtype = (16, 16, 16), 3, np.dtype(np.int16)

        def __getitem__(self, key):
            if key.start:
                raise OSError("disk gone")
            return data[key]

    with pytest.raises(OSError, match="disk gone"):
        write_ome_zarr(Failing(), tmp_path / "f.ome.zarr", chunk=8, slab_bytes=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.ome.zarr"]


def test_lfnet_convert_command(tmp_path, capsys):
    from lfnet.cli.convert import main

    np.save(tmp_path / "ct.npy", _ct((16, 18, 20)))
    main([str(tmp_path / "ct.npy"), str(tmp_path / "ct.ome.zarr")])
    assert f"wrote {tmp_path / 'ct.ome.zarr'}" in capsys.readouterr().out
    with pytest.raises(SystemExit) as info:
        main([str(tmp_path / "ct.npy"), str(tmp_path / "ct.ome.zarr")])
    assert info.value.code == 2 and "exists" in capsys.readouterr().err
    main([str(tmp_path / "ct.npy"), str(tmp_path / "ct.ome.zarr"), "overwrite=true"])
    with pytest.raises(SystemExit):
        main([str(tmp_path / "ct.npy")])
    assert "expected IN and OUT" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------ level and region
def _pyramid_of_head(tmp_path, side=64) -> Path:
    from data_gen.phantoms import head

    raw = np.rint(head(seed=0, shape=(side,) * 3).numpy() * 3000).astype(np.uint16)
    return write_ome_zarr(raw, tmp_path / "head.ome.zarr", chunk=16)


def test_level_and_region_follow_the_views(tmp_path):
    from lfnet.config.scene import build_camera

    path = _pyramid_of_head(tmp_path)
    pyr = open_pyramid(path)
    assert len(pyr.levels) == 3  # 64³, 32³, 16³

    def camera(side):  # the front face at depth 1.4: a pixel is 2 · 1.4 · tan 15° / side = 0.75 / side
        return build_camera(compose("synth", [f"camera.width={side}", f"camera.height={side}"]).camera)

    big = camera(256)
    assert choose_level(pyr, big) == 0  # the finest (1/63) is the nearest to 1/341: no level is fine enough
    assert choose_level(pyr, camera(16)) == 1  # 2/63 ≤ 0.75/16 < 4/63
    assert choose_level(pyr, camera(8)) == 2  # 4/63 ≤ 0.75/8
    assert choose_level(pyr, camera(16), fits=lambda k: k >= 2) == 2  # (level 1 over the budget: coarser)
    whole = view_region(pyr, 0, big)
    assert whole == [[0, 64], [0, 64], [0, 64]]
    zoom = build_camera(compose("synth", ["camera.width=256", "camera.height=256", "camera.fov_deg=7.5"]).camera)
    region = view_region(pyr, 0, zoom)
    assert region[0] == [0, 64] and all(b - a < 40 for a, b in region[1:])  # the views' frusta: a box along z
    assert world_frame(pyr)["world_scale"] == pytest.approx(1 / 63)


def test_a_region_renders_as_the_whole_level_does(tmp_path):
    """Read only within the frusta, placed where it sits: every view (corners and the reference) as from the whole
    level; prepare's record names the level and the region."""
    import lfnet
    from lfnet.config.scene import build_camera, build_settings, build_tf
    from lfnet.render.prepare import prepare_record

    path = _pyramid_of_head(tmp_path)
    cfg = compose("synth", ["camera.width=48", "camera.height=48", "camera.rows=3", "camera.cols=3",
                            "camera.fov_deg=9"])  # fmt: skip
    cam = build_camera(cfg.camera)
    whole = load_volume(path, level=0)
    part = load_volume(path, level=0, camera=cam)
    region = part.meta["pyramid"]["region"]
    assert part.shape == tuple(b - a for a, b in region) and np.prod(part.shape) < 0.5 * 64**3
    tf, st = build_tf(cfg.tf, whole), build_settings(cfg.render)
    views = [0, cam.reference_view, cam.n_views - 1]
    a = lfnet.render(whole, tf, cam, views=views, settings=st).rgb
    b = lfnet.render(part, tf, cam, views=views, settings=st).rgb
    torch.testing.assert_close(b, a, rtol=0, atol=2e-5)
    rec = prepare_record(part)
    assert rec["level"] == 0 and rec["region"] == region and rec["bytes_read"] > 0 and rec["cache_hits"] == 0
    assert "level" not in prepare_record(lfnet.Volume(np.zeros((4, 4, 4), np.float32)))  # today's path: no pyramid


def test_lfnet_synth_reads_a_pyramid_at_the_level_its_views_need(tmp_path):
    from lfnet.cli.synth import synth

    src = _pyramid_of_head(tmp_path)
    small = ["camera.width=8", "camera.height=8", "camera.rows=3", "camera.cols=3"]  # a pixel of 0.094: level 2
    synth(compose("synth", [f"volume.path={src}", *small, f"out={tmp_path / 'out'}", "gif=false"]))
    prep = json.loads((tmp_path / "out" / "timings.json").read_text())["prepare"]
    assert prep["level"] == 2 and prep["levels"] == 3 and prep["region"] == [[0, 16], [0, 16], [0, 16]]
    # the coarsest level is read for the intensity mapping, then served from the cache as the level shown
    assert prep["bytes_read"] == 2 * 16**3 and prep["cache_hits"] == 1
    cfg = compose("synth", [f"volume.path={src}", *TINY_CAMERA, "volume.level=0", f"out={tmp_path / 'pinned'}",
                            "gif=false"])  # fmt: skip
    synth(cfg)
    prep = json.loads((tmp_path / "pinned" / "timings.json").read_text())["prepare"]
    assert prep["level"] == 0 and prep["region"] == [[0, 64], [0, 64], [0, 64]]


@pytest.mark.parametrize("writer", ["ome-zarr-py", "ngff-zarr"])
def test_lfnet_synth_on_files_of_both_writers(tmp_path, writer):
    from lfnet.cli.synth import synth

    data = _ct((20, 24, 28))
    path = (_omezarr_py(tmp_path / "a.zarr", data, v04=True) if writer == "ome-zarr-py"
            else _ngff_zarr(tmp_path / "a.ome.zarr", data, "0.5"))  # fmt: skip
    synth(compose("synth", [f"volume.path={path}", *TINY_CAMERA, f"out={tmp_path / 'o'}", "gif=false"]))
    rec = json.loads((tmp_path / "o" / "timings.json").read_text())
    assert rec["volume"]["modality"] == "CT" and rec["prepare"]["level"] in (0, 1, 2)
    assert (tmp_path / "o" / "views.png").is_file()


def test_serve_frames_name_the_pyramid_level(tmp_path):
    """lfnet-serve on a pyramid (without a camera: the finest level whose whole fits the budget, so every orbit sees
    the whole volume): each frame header carries ``level`` (DESIGN §8)."""
    from starlette.testclient import TestClient

    from lfnet.camera import LightFieldCamera
    from lfnet.render import RenderSettings
    from lfnet.serve.app import create_app
    from lfnet.serve.protocol import Settings
    from lfnet.serve.scene import LiveScene
    from lfnet.transfer import TransferFunction

    path = write_ome_zarr(_ct((24, 24, 24)), tmp_path / "s.ome.zarr", chunk=8)
    vol = load_volume(path, memory_budget=4 * 12**3 + 1)  # level 0 (24³) over the budget, level 1 (12³) within it
    assert vol.meta["pyramid"]["level"] == 1 and vol.shape == (12, 12, 12)
    cam = LightFieldCamera.looking_at_volume(distance=1.9, rows=3, cols=3, width=16, height=16, baseline=0.02)
    scene = LiveScene(vol, TransferFunction.preset("ct_bone"), cam, RenderSettings(), settings=Settings(format="png"))
    with TestClient(create_app(scene, refine_after_ms=20)) as client, client.websocket_connect("/ws") as ws:
        for _ in range(3):
            header = ws.receive_json()
            ws.receive_bytes()
            assert header["type"] == "frame" and header["level"] == 1, header


def test_spatial_axes_in_another_order_are_read_as_z_y_x(tmp_path):
    a = _ct((10, 12, 14))  # [z, y, x]
    path = _plain(tmp_path / "xyz.zarr", [a.transpose(2, 1, 0).copy()], axes=("x", "y", "z"), scales=[[3.0, 2.0, 1.0]])
    pyr = open_pyramid(path)
    assert pyr.levels[0].shape == (10, 12, 14) and pyr.levels[0].spacing == (1.0, 2.0, 3.0)
    np.testing.assert_array_equal(pyr.read(0, [(1, 9), (2, 12), (0, 5)]), a[1:9, 2:12, 0:5])  # chunk by chunk
    pyr.cache = type(pyr.cache)(0)  # (no cache: one call)
    np.testing.assert_array_equal(pyr.read(0), a)
