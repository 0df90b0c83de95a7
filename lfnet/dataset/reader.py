"""Reading light-field data sets written by ``lfnet-generate``: validated, random access, worker-safe.

The manifest, the shard checks and the format's names live in :mod:`lfnet.dataset.manifest` (their names here stay
importable); this module reads the samples.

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

import math
import os
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from lfnet.camera import LightFieldCamera
from lfnet.dataset.manifest import (
    CAMERA_SCALARS,
    CAMERA_VECTORS,
    FORMAT_VERSION,
    MANIFEST,
    SPLITS,
    DatasetError,
    _check_size,
    check_coverage,
    check_pools,
    config_diff,
    config_hash,
    read_manifest,
    sha256_file,
    shard_name,
    split_names,
    verify_shard,
)
from lfnet.lightfield import reference_index

# fmt: off
__all__ = [
    "CAMERA_SCALARS", "CAMERA_VECTORS", "FORMAT_VERSION", "MANIFEST", "SPLITS", "DatasetError", "LightFieldDataset",
    "check_coverage", "check_pools", "collate", "config_diff", "config_hash", "open_dataset", "read_manifest",
    "sha256_file", "shard_name", "split_names", "verify_shard",
]
# fmt: on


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
