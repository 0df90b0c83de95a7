"""Data sets (issue #4): determinism, resume after a kill, sharded runs + merge, integrity checks, info, CLI.

Everything runs the real ``conf/generate.yaml`` with the ``tiny`` preset (16×16 views, 32³ phantoms, two
samples per shard), mostly for the ``head`` family alone to keep each test to seconds.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from data_gen.generate import generate
from data_gen.sampling import build_pools, sample_rng, sample_spec
from lfnet.config.hydra import compose
from lfnet.dataset.reader import (
    MANIFEST,
    DatasetError,
    LightFieldDataset,
    collate,
    open_dataset,
    read_manifest,
    sha256_file,
)

REPO = Path(__file__).resolve().parents[1]
FAMILY = "head"


def tiny_cfg(out: Path, *overrides: str):
    return compose("generate", ["preset=tiny", f"out={out}", f"families=[{FAMILY}]", "progress=false", *overrides])


def shard_digests(root: Path) -> dict[str, str]:
    return {p.name: sha256_file(p) for p in sorted(root.glob("*.h5"))}


def arrays(root: Path) -> dict[str, np.ndarray]:
    out = {}
    for p in sorted(root.glob("*.h5")):
        with h5py.File(p, "r") as f:
            f.visititems(
                lambda k, v, p=p: out.__setitem__(f"{p.name}/{k}", v[()]) if isinstance(v, h5py.Dataset) else None
            )
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """One uninterrupted tiny run; tests compare against it and copy it before tampering."""
    out = tmp_path_factory.mktemp("reference")
    generate(tiny_cfg(out))
    return out / FAMILY


@pytest.fixture
def copy(reference, tmp_path) -> Path:
    dst = tmp_path / FAMILY
    shutil.copytree(reference, dst)
    return dst


# ---------------------------------------------------------------- sampling
def test_sample_stream_depends_only_on_seed_split_index():
    a = sample_rng(0, "head", "train", 5).uniform(size=4)
    assert np.array_equal(a, sample_rng(0, "head", "train", 5).uniform(size=4))
    for other in (
        sample_rng(1, "head", "train", 5),
        sample_rng(0, "head", "unseen_tf", 5),
        sample_rng(0, "head", "train", 6),
        sample_rng(0, "heart", "train", 5),
    ):
        assert not np.array_equal(a, other.uniform(size=4))
    with pytest.raises(ValueError, match="unknown split"):
        sample_rng(0, "head", "val", 0)


def test_pools_are_disjoint_by_construction():
    cfg = compose("generate", ["preset=tiny"])
    pools = build_pools("head", cfg.head, seed=0)
    assert pools.subjects == {
        "train": ["head:0", "head:1", "head:2"],
        "unseen_volume": ["head:3", "head:4"],
        "unseen_tf": ["head:0", "head:1", "head:2"],
    }
    assert pools.tfs["unseen_volume"] == pools.tfs["train"]
    assert not set(pools.tfs["train"]) & set(pools.tfs["unseen_tf"])
    assert "preset:head_mixed" in pools.tfs["unseen_tf"] and "random:2" in pools.tfs["unseen_tf"]
    with pytest.raises(ValueError, match="not disjoint"):
        build_pools("head", {"subjects": {"train": [0, 1], "unseen_volume": [1]}, "tfs": cfg.head.tfs}, seed=0)
    spec = sample_spec(0, "head", "unseen_volume", 3, pools, cfg.camera)
    assert spec.volume_id in pools.subjects["unseen_volume"] and spec.tf_id in pools.tfs["train"]
    assert spec.camera.grid == (8, 8) and 1.8 - 1e-9 <= np.linalg.norm(spec.camera.eye) <= 2.6 + 1e-9


def test_subjects_from_a_folder_of_files_split_by_file(tmp_path):
    vols = tmp_path / "vols"
    vols.mkdir()
    rng = np.random.default_rng(0)
    for k in range(3):
        np.save(vols / f"sub{k}.npy", rng.uniform(size=(12, 14, 16)).astype(np.float32))
    (vols / "notes.txt").write_text("not a volume")
    generate(
        tiny_cfg(
            tmp_path / "out",
            f"volumes.dir={vols}",
            "volumes.shape=[16,16,16]",
            "head.samples={train: 2, unseen_volume: 1, unseen_tf: 1}",
        )
    )
    m = read_manifest(tmp_path / "out" / FAMILY)
    train, unseen = m["pools"]["subjects"]["train"], m["pools"]["subjects"]["unseen_volume"]
    assert sorted(train + unseen) == ["file:sub0.npy", "file:sub1.npy", "file:sub2.npy"] and len(unseen) == 1
    item = open_dataset(tmp_path / "out" / FAMILY)["unseen_volume"][0]
    assert item["volume_id"] == unseen[0]


# ---------------------------------------------------------------- format and reading
def test_items_have_the_documented_layout_and_match_a_direct_render(reference):
    from data_gen.sampling import make_tf
    from lfnet.render import HEURISTICS, render

    ds = LightFieldDataset(reference, "train")
    assert len(ds) == 4 and ds.grid == (8, 8) and ds.image_size == (16, 16)
    item = ds[1]
    assert item["lightfield"].dtype == torch.uint8 and item["lightfield"].shape == (64, 3, 16, 16)
    assert set(item["depth"]) == set(HEURISTICS)
    assert all(d.dtype == torch.float32 and d.shape == (1, 16, 16) for d in item["depth"].values())
    cfg = tiny_cfg(reference.parent)
    pools = build_pools("head", cfg.head, 0)
    spec = sample_spec(0, "head", "train", 1, pools, cfg.camera)
    assert item["camera"] == spec.camera and item["volume_id"] == spec.volume_id and item["tf_id"] == spec.tf_id
    # the stored reference view and Z-buffer equal a separate render of the reference view alone
    from data_gen.sampling import SubjectCache

    vol = SubjectCache(cfg.head, cfg.volumes).get(spec.volume_id)
    res = render(vol, make_tf(spec.tf_id), spec.camera, views="reference", heuristics=HEURISTICS)
    ref = spec.camera.reference_view
    assert torch.equal(item["lightfield"][ref], (res.rgb[0].clamp(0, 1) * 255).round().to(torch.uint8))
    for h in HEURISTICS:
        assert torch.equal(item["depth"][h], res.depth[h][0])
    part = ds.get(1, views=[ref, 0], heuristics=["two_layer"])
    assert torch.equal(part["lightfield"], item["lightfield"][[ref, 0]]) and list(part["depth"]) == ["two_layer"]


def test_dataset_works_in_dataloader_workers(reference):
    import pickle

    ds = LightFieldDataset(reference, "unseen_tf")
    first = ds[0]["lightfield"]
    clone = pickle.loads(pickle.dumps(ds))
    assert clone._files == {} and torch.equal(clone[0]["lightfield"], first)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, num_workers=1, collate_fn=collate)
    (batch,) = list(loader)
    assert batch["lightfield"].shape == (2, 64, 3, 16, 16) and torch.equal(batch["lightfield"][0], first)
    assert batch["depth"]["two_layer"].shape == (2, 1, 16, 16) and len(batch["camera"]) == 2


# ---------------------------------------------------------------- determinism, resume, distribution
def test_two_runs_give_byte_identical_shards(reference, tmp_path):
    generate(tiny_cfg(tmp_path))
    assert shard_digests(tmp_path / FAMILY) == shard_digests(reference)
    a, b = arrays(tmp_path / FAMILY), arrays(reference)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a)
    stats = json.loads((tmp_path / "generation_stats.json").read_text())[FAMILY]
    assert stats["samples"] == 8 and stats["render_s"] > 0 and 0 < stats["write_fraction"] < 1


def test_kill_then_resume_ends_with_the_same_bytes(reference, tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "lfnet.cli.generate",
        "preset=tiny",
        f"out={tmp_path}",
        f"families=[{FAMILY}]",
        "progress=false",
        "pause_after_shard_s=30",
    ]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    first = tmp_path / FAMILY / "train-00000.h5"
    try:
        deadline = time.monotonic() + 120
        while not first.exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "the generator never finished its first shard"
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    done = sorted(p.name for p in (tmp_path / FAMILY).glob("*.h5"))
    assert done == ["train-00000.h5"]
    with pytest.raises(DatasetError, match="incomplete"):
        open_dataset(tmp_path / FAMILY)
    generate(tiny_cfg(tmp_path))  # the same command again
    assert shard_digests(tmp_path / FAMILY) == shard_digests(reference)
    assert not list((tmp_path / FAMILY).glob(".*tmp*"))
    assert read_manifest(tmp_path / FAMILY)["complete"] is True


def test_sharded_run_and_merge_equal_a_single_run(reference, tmp_path):
    generate(tiny_cfg(tmp_path, "shard_index=1", "num_shards=2"))
    with pytest.raises(FileNotFoundError, match="merge=true"):
        open_dataset(tmp_path / FAMILY)
    with pytest.raises(DatasetError, match="lacks"):
        generate(tiny_cfg(tmp_path, "merge=true"))
    generate(tiny_cfg(tmp_path, "shard_index=0", "num_shards=2"))
    generate(tiny_cfg(tmp_path, "merge=true"))
    assert shard_digests(tmp_path / FAMILY) == shard_digests(reference)
    splits = open_dataset(tmp_path / FAMILY, verify="eager")
    assert {s: len(d) for s, d in splits.items()} == {"train": 4, "unseen_volume": 2, "unseen_tf": 2}


# ---------------------------------------------------------------- integrity
def test_truncated_shard_is_named(copy):
    shard = copy / "train-00001.h5"
    with open(shard, "r+b") as f:
        f.truncate(shard.stat().st_size // 2)
    with pytest.raises(DatasetError, match=r"train-00001\.h5 is truncated"):
        LightFieldDataset(copy, "train")


def test_corrupted_byte_fails_the_checksum_before_data_is_returned(copy):
    shard = copy / "train-00000.h5"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    ds = LightFieldDataset(copy, "train")  # lazy: the size is right
    assert ds[3]["lightfield"].shape[0] == 64  # another shard reads fine
    with pytest.raises(DatasetError, match=r"train-00000\.h5 is corrupt: checksum mismatch"):
        ds[0]
    with pytest.raises(DatasetError, match=r"train-00000\.h5 is corrupt"):
        LightFieldDataset(copy, "train", verify="eager")


def test_changed_config_is_refused_naming_the_field(copy):
    out = copy.parent
    with pytest.raises(ValueError, match=r"camera\.width: 24 != 16"):
        generate(tiny_cfg(out, "camera.width=24"))
    changed = read_manifest(copy)["config"]
    changed["seed"] = 7
    with pytest.raises(DatasetError, match=r"different config: seed: 7 != 0"):
        open_dataset(copy, expected_config=changed)
    m = json.loads((copy / MANIFEST).read_text())
    m["config"]["camera"]["baseline"] = 0.5  # the manifest no longer describes the shards
    (copy / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(DatasetError, match=r"unseen_tf-00000\.h5 was generated with a different config.*baseline"):
        LightFieldDataset(copy, "unseen_tf")[0]


def test_disjoint_pools_are_checked_on_open(copy):
    m = json.loads((copy / MANIFEST).read_text())
    m["pools"]["tfs"]["unseen_tf"].append(m["pools"]["tfs"]["train"][0])
    (copy / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="not disjoint: tfs"):
        open_dataset(copy)


def test_ids_outside_the_split_pool_are_refused(copy):
    m = json.loads((copy / MANIFEST).read_text())
    m["pools"]["subjects"]["unseen_volume"] = ["head:9"]
    (copy / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(DatasetError, match=r"unseen_volume-00000\.h5: ids outside"):
        LightFieldDataset(copy, "unseen_volume")[0]


# ---------------------------------------------------------------- info and CLI
def test_info_prints_a_summary_and_writes_a_preview(reference, tmp_path, capsys):
    generate(tiny_cfg(tmp_path, "info=true", f"data.root={reference.parent}"))
    text = capsys.readouterr().out
    assert "unseen_volume" in text and "8×8 views of 16×16 px" in text
    png = tmp_path / f"preview_{FAMILY}.png"
    from PIL import Image

    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] > 100 and im.size[1] > 100
        assert np.asarray(im.convert("L")).std() > 0


def test_cli_bad_preset_is_one_line_and_exit_code_2(tmp_path):
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    res = subprocess.run(
        [sys.executable, "-m", "lfnet.cli.generate", "preset=nope", f"out={tmp_path}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: unknown preset 'nope'") and "tiny" in lines[0]
