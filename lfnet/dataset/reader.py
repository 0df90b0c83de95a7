"""Reading light-field data sets written by ``lfnet-generate``: validated, random access, worker-safe.

A data set is one folder (DESIGN §4, ``docs/datasets.md``) with ``manifest.json`` and HDF5 shards
``{split}-{shard:05d}.h5``. Opening it checks, before any data is returned:

- the manifest: format version, completeness, that every split's shards cover its samples exactly once,
  and that the pools are disjoint (``unseen_volume`` subjects ∉ training subjects, ``unseen_tf`` TFs ∉
  training TFs);
- every shard of the split exists with the size the manifest records (at open);
- every shard's SHA-256, its generating config (must equal the manifest's), its sample count and that its
  volume/TF ids come from its split's pools (lazily, on the first read from that shard in each process,
  or all at open with ``verify="eager"``).

Any failure raises :class:`DatasetError` (a ``ValueError``) naming the shard or field.

Convention:
    Items are dicts: ``lightfield`` uint8 ``[V, 3, H, W]`` in view order ``i = row·cols + col`` (DESIGN §3),
    ``depth`` heuristic → float32 ``[1, H, W]`` reference-view Z-buffer in [0, 1], ``camera`` a
    :class:`~lfnet.camera.LightFieldCamera`, ``volume_id``, ``tf_id``, ``grid`` ``(rows, cols)``,
    ``reference_index`` ``(r, c)``, ``index`` (within the split).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from lfnet.camera import LightFieldCamera
from lfnet.lightfield import reference_index

# fmt: off
__all__ = [
    "CAMERA_SCALARS", "CAMERA_VECTORS", "FORMAT_VERSION", "MANIFEST", "SPLITS", "DatasetError", "LightFieldDataset",
    "check_coverage", "check_pools", "collate", "config_diff", "config_hash", "open_dataset", "read_manifest",
    "sha256_file", "shard_name", "split_names", "verify_shard",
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


def _to_camera(d: Mapping[str, np.ndarray], j: int, grid: Sequence[int], size: Sequence[int]) -> LightFieldCamera:
    def opt(x) -> float | None:
        x = float(x)
        return None if math.isnan(x) else x

    scalars = {k: float(d[k][j]) for k in ("baseline", "near", "far")}
    vectors = {k: tuple(float(v) for v in d[k][j]) for k in CAMERA_VECTORS}
    return LightFieldCamera(rows=int(grid[0]), cols=int(grid[1]), fov_deg=float(d["fov"][j]), width=int(size[1]),
                            height=int(size[0]), convergence=opt(d["convergence"][j]),
                            clip_depth=opt(d["clip_depth"][j]), **scalars, **vectors)  # fmt: skip


class LightFieldDataset(torch.utils.data.Dataset):
    """One split of a data set, for random access (``torch.utils.data.Dataset``).

    HDF5 files are opened lazily, once per process (safe with ``DataLoader`` workers, forked or spawned), and
    each shard is verified (checksum, config, ids) before its first sample is returned in that process.

    Args:
        root: the data set's folder (holding ``manifest.json``).
        split: ``train``, ``unseen_volume`` or ``unseen_tf``.
        verify: ``"lazy"`` (per shard on first access) or ``"eager"`` (every shard of the split now).
        expected_config: when given, the manifest's generating config must equal it (else an error names the
            differing fields).
        manifest: an already validated manifest (skips re-reading it).

    Raises:
        FileNotFoundError, DatasetError: see :func:`read_manifest` and :func:`verify_shard`.
    """

    def __init__(self, root: str | os.PathLike, split: str, verify: str = "lazy",
                 expected_config: Mapping | None = None, manifest: Mapping | None = None) -> None:  # fmt: skip
        self.root = Path(root)
        self.manifest = dict(manifest) if manifest is not None else read_manifest(self.root)
        if split not in self.manifest["splits"]:
            raise DatasetError(
                f"{self.root}: no split {split!r}; this data set has {', '.join(self.manifest['splits'])}"
            )
        if verify not in ("lazy", "eager"):
            raise ValueError(f"verify must be 'lazy' or 'eager'; got {verify!r}")
        if expected_config is not None and config_hash(dict(expected_config)) != config_hash(self.manifest["config"]):
            diff = config_diff(dict(expected_config), self.manifest["config"])
            raise DatasetError(
                f"{self.root / MANIFEST}: the data set was generated with a different config: "
                f"{'; '.join(diff[:3])} (expected != manifest)"
            )
        self.split = split
        entries = sorted(
            (e for e in self.manifest["shards"].values() if e["split"] == split),
            key=lambda e: int(e["start"]),
        )
        self._names = [e["name"] for e in entries]
        self._starts = [int(e["start"]) for e in entries]
        self._len = int(self.manifest["splits"][split]["n_samples"])
        for name in self._names:
            _check_size(self.root, self.manifest, name)
        self.grid = tuple(int(v) for v in self.manifest["grid"])
        self.image_size = tuple(int(v) for v in self.manifest["image_size"])
        self.heuristics = tuple(self.manifest["heuristics"])
        self.reference_index = reference_index(self.grid)
        self._verified: set[str] = set()
        self._files: dict[str, object] = {}
        self._cameras: dict[str, dict[str, np.ndarray]] = {}
        self._pid = os.getpid()
        if verify == "eager":
            for name in self._names:
                self._verify(name)

    def __len__(self) -> int:
        return self._len

    def __repr__(self) -> str:
        return f"LightFieldDataset({str(self.root)!r}, {self.split!r}, n={self._len}, grid={self.grid})"

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_files"] = {}
        state["_cameras"] = {}
        return state

    def _verify(self, name: str) -> None:
        if name not in self._verified:
            verify_shard(self.root, self.manifest, name)
            self._verified.add(name)

    def _file(self, name: str):
        import h5py

        if os.getpid() != self._pid:  # a forked worker: never share the parent's HDF5 handles
            self._files, self._cameras, self._pid = {}, {}, os.getpid()
        f = self._files.get(name)
        if f is None:
            self._verify(name)
            f = h5py.File(self.root / name, "r")
            self._files[name] = f
            self._cameras[name] = {k: f["camera"][k][()] for k in (*CAMERA_VECTORS, *CAMERA_SCALARS)}
        return f

    def locate(self, index: int) -> tuple[str, int]:
        """``(shard name, row within the shard)`` of a sample index (negative indices count from the end)."""
        i = int(index)
        if i < 0:
            i += self._len
        if not 0 <= i < self._len:
            raise IndexError(f"index {index} out of range for {self._len} samples of split {self.split!r}")
        k = bisect_right(self._starts, i) - 1
        return self._names[k], i - self._starts[k]

    def get(self, index: int, views: Sequence[int] | None = None, heuristics: Sequence[str] | None = None) -> dict:
        """A sample, optionally with only some ``views`` (reads only their chunks) and ``heuristics``."""
        name, j = self.locate(index)
        f = self._file(name)
        if views is None:
            lf = f["lightfield"][j]
        else:
            idx = [int(v) for v in views]
            lf = np.stack([f["lightfield"][j, v] for v in idx])
        hs = self.heuristics if heuristics is None else tuple(heuristics)
        unknown = set(hs) - set(self.heuristics)
        if unknown:
            raise ValueError(f"heuristics {sorted(unknown)} not in the data set; it has {self.heuristics}")
        depth = {h: torch.from_numpy(f["depth"][h][j]) for h in hs}
        vid, tid = f["volume_id"][j], f["tf_id"][j]
        return {
            "lightfield": torch.from_numpy(np.ascontiguousarray(lf)),
            "depth": depth,
            "camera": _to_camera(self._cameras[name], j, self.grid, self.image_size),
            "volume_id": vid.decode() if isinstance(vid, bytes) else str(vid),
            "tf_id": tid.decode() if isinstance(tid, bytes) else str(tid),
            "grid": self.grid,
            "reference_index": self.reference_index,
            "index": int(index) % self._len,
        }

    def __getitem__(self, index: int) -> dict:
        return self.get(index)

    def close(self) -> None:
        """Close the open HDF5 files of this process."""
        for f in self._files.values():
            f.close()
        self._files, self._cameras = {}, {}

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order varies
        try:
            if os.getpid() == self._pid:
                self.close()
        except Exception:
            pass


def open_dataset(
    root: str | os.PathLike, verify: str = "lazy", expected_config: Mapping | None = None
) -> dict[str, LightFieldDataset]:
    """Open every split of a data set after validating its manifest.

    Returns:
        split name → :class:`LightFieldDataset`.

    >>> # splits = open_dataset("data/head"); sample = splits["train"][0]
    """
    manifest = read_manifest(root)
    return {
        s: LightFieldDataset(root, s, verify=verify, expected_config=expected_config, manifest=manifest)
        for s in split_names(manifest)
    }


def split_names(manifest: Mapping) -> list[str]:
    """The manifest's splits in the canonical order (``train``, ``unseen_volume``, ``unseen_tf``, others)."""
    names = list(manifest["splits"])
    return [s for s in SPLITS if s in names] + sorted(s for s in names if s not in SPLITS)


def collate(batch: Sequence[Mapping]) -> dict:
    """Stack a list of items into a batch: tensors gain a leading axis, cameras and ids stay lists.

    Light fields of one batch must share their shape (crop first if needed).
    """
    out: dict = {
        "lightfield": torch.stack([b["lightfield"] for b in batch]),
        "depth": {h: torch.stack([b["depth"][h] for b in batch]) for h in batch[0]["depth"]},
    }
    for key in batch[0]:
        if key not in out:
            out[key] = [b[key] for b in batch]
    return out
