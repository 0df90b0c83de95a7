"""HDF5 shard writing that is safe to interrupt: a shard is written under a temporary name, synced and
renamed when complete; JSON files (the manifest) are replaced atomically the same way.

The layout of a shard (DESIGN §4, ``docs/datasets.md``), for ``N`` samples of ``V`` views of ``H×W``:

- ``lightfield`` uint8 ``[N, V, 3, H, W]``, one chunk per view, gzip-compressed;
- ``depth/{heuristic}`` float32 ``[N, 1, H, W]``: the reference view's Z-buffer, one chunk per sample;
- ``camera/{eye, target, up}`` float64 ``[N, 3]``, ``camera/{baseline, fov, near, far, convergence,
  clip_depth}`` float64 ``[N]`` (``fov`` is the vertical field of view in degrees; NaN means "none");
- ``volume_id``, ``tf_id`` UTF-8 strings ``[N]``, ``sample_index`` int64 ``[N]`` (index within the split);
- attributes: ``format_version``, ``grid``, ``reference_index``, ``image_size`` (H, W), ``heuristics``,
  ``family``, ``split``, ``shard``, ``start``, ``count``, ``config`` (JSON) and ``config_hash``.

HDF5 files written this way are byte-identical for identical contents (no timestamps are stored).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import h5py
import numpy as np

from lfnet.camera import LightFieldCamera
from lfnet.dataset.reader import CAMERA_SCALARS, CAMERA_VECTORS, FORMAT_VERSION, sha256_file
from lfnet.lightfield import reference_index

__all__ = ["ShardInfo", "ShardWriter", "sha256_file", "write_json_atomic"]


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def write_json_atomic(path: str | os.PathLike, obj) -> None:
    """Write ``obj`` as JSON to ``path`` via a temporary file and an atomic rename."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    text = json.dumps(obj, sort_keys=True) + "\n"  # no indent: the C encoder, ~10× faster for a manifest
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


@dataclass(frozen=True)
class ShardInfo:
    """A completed shard as recorded in the manifest."""

    name: str
    split: str
    shard: int
    start: int
    count: int
    bytes: int
    sha256: str

    def to_dict(self) -> dict:
        return asdict(self)


class ShardWriter:
    """Writes one shard; use as a context manager and call :meth:`commit` when every sample is written.

    Leaving the ``with`` block without :meth:`commit` (an exception, an interrupt) removes the temporary
    file, so an incomplete shard never carries the final name.

    Args:
        path: the shard's final path (``{split}-{shard:05d}.h5``).
        count: number of samples ``N``.
        grid: ``(rows, cols)``; ``height``, ``width``: image size.
        heuristics: the depth heuristics to store.
        attrs: file attributes (``split``, ``shard``, ``start``, ``config``, …); ``format_version``, ``grid``,
            ``reference_index``, ``image_size``, ``heuristics`` and ``count`` are added.
        compression, level: HDF5 filter for the light field and depth (``"gzip"`` level 0–9, or ``None``).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        count: int,
        grid: tuple[int, int],
        height: int,
        width: int,
        heuristics,
        attrs: dict,
        compression: str | None = "gzip",
        level: int = 4,
    ) -> None:
        self.path = Path(path)
        self.count = int(count)
        self.grid = (int(grid[0]), int(grid[1]))
        self.size = (int(height), int(width))
        self.heuristics = tuple(heuristics)
        self.tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        self._written = np.zeros(self.count, bool)
        self.tmp.unlink(missing_ok=True)
        self._f = h5py.File(self.tmp, "w")
        rows, cols = self.grid
        H, W = self.size
        V = rows * cols
        f = self._f
        for k, v in attrs.items():
            f.attrs[k] = v
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["grid"] = np.asarray(self.grid, np.int64)
        f.attrs["reference_index"] = np.asarray(reference_index(self.grid), np.int64)
        f.attrs["image_size"] = np.asarray(self.size, np.int64)
        f.attrs["heuristics"] = json.dumps(list(self.heuristics))
        f.attrs["count"] = self.count
        opts = {"compression": compression, "compression_opts": level} if compression == "gzip" else {}
        if compression not in ("gzip", None):
            raise ValueError(f"writer.compression must be 'gzip' or null; got {compression!r}")
        n = self.count
        f.create_dataset("lightfield", (n, V, 3, H, W), np.uint8, chunks=(1, 1, 3, H, W), **opts)
        depth = f.create_group("depth")
        for h in self.heuristics:
            depth.create_dataset(h, (n, 1, H, W), np.float32, chunks=(1, 1, H, W), shuffle=bool(opts), **opts)
        # small per-sample fields are gathered in memory and written once, at commit
        self._meta = {f"camera/{k}": np.zeros((n, 3)) for k in CAMERA_VECTORS}
        self._meta.update({f"camera/{k}": np.zeros(n) for k in CAMERA_SCALARS})
        self._meta["sample_index"] = np.zeros(n, np.int64)
        self._ids: dict[str, list[str]] = {"volume_id": [""] * n, "tf_id": [""] * n}

    def write(
        self,
        j: int,
        lightfield: np.ndarray,
        depth: dict[str, np.ndarray],
        camera: LightFieldCamera,
        volume_id: str,
        tf_id: str,
        sample_index: int,
    ) -> None:
        """Store sample ``j`` of the shard.

        Args:
            lightfield: uint8 ``[V, 3, H, W]``.
            depth: heuristic → float32 ``[1, H, W]`` reference-view Z-buffer (every heuristic of the shard).
        """
        rows, cols = self.grid
        H, W = self.size
        want = (rows * cols, 3, H, W)
        if lightfield.shape != want or lightfield.dtype != np.uint8:
            raise ValueError(f"lightfield must be uint8 {want}; got {lightfield.dtype} {lightfield.shape}")
        if camera.grid != self.grid or (camera.height, camera.width) != self.size:
            raise ValueError(f"camera {camera.grid} {camera.height}×{camera.width} does not match the shard")
        missing = set(self.heuristics) - set(depth)
        if missing:
            raise ValueError(f"depth lacks heuristics {sorted(missing)}")
        f = self._f
        f["lightfield"][j] = lightfield
        for h in self.heuristics:
            f["depth"][h][j] = np.asarray(depth[h], np.float32).reshape(1, H, W)
        cam = camera.to_dict()
        cam["fov"] = cam["fov_deg"]
        for k in (*CAMERA_VECTORS, *CAMERA_SCALARS):
            self._meta[f"camera/{k}"][j] = np.nan if cam[k] is None else cam[k]
        self._meta["sample_index"][j] = int(sample_index)
        self._ids["volume_id"][j], self._ids["tf_id"][j] = volume_id, tf_id
        self._written[j] = True

    def commit(self, split: str, shard: int, start: int) -> ShardInfo:
        """Close, sync, hash and rename the shard to its final name.

        Raises:
            ValueError: when a sample was never written.
        """
        if not self._written.all():
            missing = np.flatnonzero(~self._written).tolist()
            raise ValueError(f"{self.path.name}: samples {missing} were not written")
        for k, v in self._meta.items():
            self._f.create_dataset(k, data=v)
        for k, v in self._ids.items():
            self._f.create_dataset(k, data=np.asarray(v, dtype=object), dtype=h5py.string_dtype())
        self._f.flush()
        self._f.close()
        with open(self.tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        digest = sha256_file(self.tmp)
        size = self.tmp.stat().st_size
        os.replace(self.tmp, self.path)
        _fsync_dir(self.path.parent)
        return ShardInfo(self.path.name, split, int(shard), int(start), self.count, int(size), digest)

    def abort(self) -> None:
        """Drop the temporary file."""
        try:
            if self._f.id.valid:
                self._f.close()
        finally:
            self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.tmp.exists():
            self.abort()
