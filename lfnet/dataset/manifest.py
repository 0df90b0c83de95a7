"""The data-set format's manifest and shards: names, the checks that run before a sample is read, and the errors.

A data set is one folder (DESIGN §4, ``docs/datasets.md``) with ``manifest.json`` and HDF5 shards
``{split}-{shard:05d}.h5``. :func:`read_manifest` checks the manifest (format version, completeness, that every
split's shards cover its samples exactly once, that the pools are disjoint); :func:`verify_shard` checks one shard
against it (size, SHA-256, generating config, sample count, ids from its split's pools). Any failure raises
:class:`DatasetError` (a ``ValueError``) naming the shard or field. :mod:`lfnet.dataset.reader` reads the samples.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

# fmt: off
__all__ = [
    "CAMERA_SCALARS", "CAMERA_VECTORS", "FORMAT_VERSION", "MANIFEST", "SPLITS", "DatasetError", "check_coverage",
    "check_pools", "config_diff", "config_hash", "read_manifest", "sha256_file", "shard_name", "split_names",
    "verify_shard",
]
# fmt: on

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SPLITS = ("train", "unseen_volume", "unseen_tf")
CAMERA_VECTORS = ("eye", "target", "up")
CAMERA_SCALARS = ("baseline", "fov", "near", "far", "convergence", "clip_depth")


class DatasetError(ValueError):
    """A data set that must not be read: missing, incomplete, truncated, corrupt or inconsistent."""


def shard_name(split: str, shard: int) -> str:
    """``{split}-{shard:05d}.h5``.

    >>> shard_name("train", 3)
    'train-00003.h5'
    """
    return f"{split}-{int(shard):05d}.h5"


def config_hash(cfg: Mapping) -> str:
    """SHA-256 of a config's canonical JSON (sorted keys)."""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def config_diff(a, b, prefix: str = "") -> list[str]:
    """Dotted keys where two configs differ, each as ``"key: A != B"``.

    >>> config_diff({"camera": {"width": 16}}, {"camera": {"width": 32}})
    ['camera.width: 16 != 32']
    """
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            key = f"{prefix}.{k}" if prefix else str(k)
            if k not in a or k not in b:
                out.append(f"{key}: {a.get(k, '<absent>')!r} != {b.get(k, '<absent>')!r}")
            else:
                out += config_diff(a[k], b[k], key)
        return out
    return [] if a == b else [f"{prefix or '<root>'}: {a!r} != {b!r}"]


def check_pools(pools: Mapping) -> None:
    """Check a manifest's pools: no duplicates, held-out pools disjoint from the training pools.

    Args:
        pools: ``{"subjects": {split: [ids]}, "tfs": {split: [ids]}}``.

    Raises:
        DatasetError: naming the overlapping ids.
    """
    try:
        subjects, tfs = pools["subjects"], pools["tfs"]
    except (KeyError, TypeError) as exc:
        raise DatasetError(f"pools must have 'subjects' and 'tfs'; got {pools!r}") from exc
    for kind, pool in (("subjects", subjects), ("tfs", tfs)):
        for split, ids in pool.items():
            if len(set(ids)) != len(ids):
                dup = sorted({i for i in ids if list(ids).count(i) > 1})
                raise DatasetError(f"{kind} pool of split {split!r} lists {dup} more than once")
    for kind, pool, held_out in (("subjects", subjects, "unseen_volume"), ("tfs", tfs, "unseen_tf")):
        common = set(pool.get("train", [])) & set(pool.get(held_out, []))
        if common:
            raise DatasetError(f"pools are not disjoint: {kind} {sorted(common)} are in both 'train' and {held_out!r}")


def check_coverage(manifest: Mapping, where: str) -> None:
    """Check that every split's shards cover samples ``0 … n−1`` exactly once, in shard order.

    Raises:
        DatasetError: naming the missing, extra or misplaced shards.
    """
    shards = manifest.get("shards", {})
    for split, info in manifest["splits"].items():
        n, size = int(info["n_samples"]), int(info["shard_size"])
        expected = {shard_name(split, k): (k * size, min(size, n - k * size)) for k in range(math.ceil(n / size))}
        have = {name: e for name, e in shards.items() if e["split"] == split}
        missing = sorted(set(expected) - set(have))
        extra = sorted(set(have) - set(expected))
        if missing:
            raise DatasetError(
                f"{where}: incomplete: split {split!r} lacks {len(missing)} of {len(expected)} shards "
                f"({', '.join(missing[:4])}{', …' if len(missing) > 4 else ''}); re-run the same "
                "lfnet-generate command (same out=) to resume it, or merge=true after a sharded run"
            )
        if extra:
            raise DatasetError(f"{where}: shards {extra} do not belong to split {split!r} of this data set")
        for name, (start, count) in expected.items():
            if (int(have[name]["start"]), int(have[name]["count"])) != (start, count):
                raise DatasetError(
                    f"{where}: shard {name} holds samples {have[name]['start']}+{have[name]['count']}, "
                    f"expected {start}+{count}"
                )


def read_manifest(root: str | os.PathLike, require_complete: bool = True) -> dict:
    """Read and validate a data set's ``manifest.json``.

    Raises:
        FileNotFoundError: when the folder or its manifest does not exist.
        DatasetError: for a bad version, incomplete shard coverage or overlapping pools.
    """
    root = Path(root)
    path = root / MANIFEST
    if not path.is_file():
        subs = sorted(p.parent.name for p in root.glob(f"*/{MANIFEST}")) if root.is_dir() else []
        if subs:
            raise FileNotFoundError(
                f"{root} holds several data sets ({', '.join(subs)}); open one of them, e.g. {root / subs[0]}"
            )
        parts = sorted(root.glob("manifest.part-*.json")) if root.is_dir() else []
        hint = "; it has partial manifests: run lfnet-generate ... merge=true" if parts else ""
        raise FileNotFoundError(f"no data set at {root}: {MANIFEST} not found{hint}")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc})") from exc
    for key in ("format_version", "config", "splits", "shards", "pools", "grid", "image_size", "heuristics"):
        if key not in manifest:
            raise DatasetError(f"{path}: manifest lacks {key!r}")
    if manifest["format_version"] != FORMAT_VERSION:
        raise DatasetError(
            f"{path}: format version {manifest['format_version']} is not supported (this lfnet reads {FORMAT_VERSION})"
        )
    check_pools(manifest["pools"])
    if require_complete:
        check_coverage(manifest, str(path))
    return manifest


def _as_pools_for(manifest: Mapping, split: str) -> tuple[set[str], set[str]]:
    return set(manifest["pools"]["subjects"][split]), set(manifest["pools"]["tfs"][split])


def sha256_file(path: str | os.PathLike, block: int = 1 << 22) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            h.update(chunk)
    return h.hexdigest()


def _check_size(root: Path, manifest: Mapping, name: str) -> Path:
    path = root / name
    if not path.is_file():
        raise FileNotFoundError(f"shard {path} listed in the manifest does not exist")
    size, want = path.stat().st_size, int(manifest["shards"][name]["bytes"])
    if size != want:
        raise DatasetError(f"shard {path} is truncated or altered: {size} bytes, the manifest records {want}")
    return path


def verify_shard(root: str | os.PathLike, manifest: Mapping, name: str) -> None:
    """Check one shard against the manifest: size, SHA-256, format, generating config, counts and ids.

    Raises:
        FileNotFoundError: when the shard is missing.
        DatasetError: naming the shard and what is wrong with it.
    """
    import h5py

    path = _check_size(Path(root), manifest, name)
    entry = manifest["shards"][name]
    digest = sha256_file(path)
    if digest != entry["sha256"]:
        raise DatasetError(
            f"shard {path} is corrupt: checksum mismatch (sha256 {digest[:12]}…, the manifest records "
            f"{entry['sha256'][:12]}…); delete it and re-run lfnet-generate with the same config to "
            "rewrite it"
        )
    try:
        with h5py.File(path, "r") as f:
            version = int(f.attrs["format_version"])
            shard_cfg = json.loads(f.attrs["config"])
            count = int(f.attrs["count"])
            split = str(f.attrs["split"])
            vol_ids = [v.decode() if isinstance(v, bytes) else str(v) for v in f["volume_id"][()]]
            tf_ids = [v.decode() if isinstance(v, bytes) else str(v) for v in f["tf_id"][()]]
            index = f["sample_index"][()]
            n_lf = f["lightfield"].shape[0]
            heuristics = set(f["depth"].keys())
    except (OSError, KeyError) as exc:
        raise DatasetError(f"shard {path} cannot be read as a data-set shard: {exc}") from exc
    if version != FORMAT_VERSION:
        raise DatasetError(f"shard {path}: format version {version}, expected {FORMAT_VERSION}")
    if config_hash(shard_cfg) != config_hash(manifest["config"]):
        diff = config_diff(shard_cfg, manifest["config"])
        raise DatasetError(
            f"shard {path} was generated with a different config than the manifest: "
            f"{'; '.join(diff[:3])} (shard != manifest)"
        )
    if split != entry["split"] or count != int(entry["count"]) or n_lf != count or len(index) != count:
        raise DatasetError(
            f"shard {path}: holds {n_lf} samples of split {split!r}; the manifest records "
            f"{entry['count']} of {entry['split']!r}"
        )
    if not np.array_equal(index, np.arange(int(entry["start"]), int(entry["start"]) + count)):
        raise DatasetError(f"shard {path}: sample indices {index.tolist()} do not match the manifest")
    missing_h = set(manifest["heuristics"]) - heuristics
    if missing_h:
        raise DatasetError(f"shard {path}: lacks depth heuristics {sorted(missing_h)}")
    subjects, tfs = _as_pools_for(manifest, split)
    bad_v, bad_t = sorted(set(vol_ids) - subjects), sorted(set(tf_ids) - tfs)
    if bad_v or bad_t:
        raise DatasetError(
            f"shard {path}: ids outside the {split!r} pools of the manifest: volumes {bad_v}, tfs {bad_t}"
        )


def split_names(manifest: Mapping) -> list[str]:
    """The manifest's splits in the canonical order (``train``, ``unseen_volume``, ``unseen_tf``, others)."""
    names = list(manifest["splits"])
    return [s for s in SPLITS if s in names] + sorted(s for s in names if s not in SPLITS)
