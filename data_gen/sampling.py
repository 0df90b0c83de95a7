"""What goes into each sample of a data set: per-split pools of subjects and transfer functions, and the
per-sample draws (subject, TF, camera) from a random stream that depends only on ``(seed, family, split, i)``.

Convention:
    Splits are built by construction from disjoint pools (DESIGN §4, ``docs/datasets.md``):

    - ``train``: subjects ``subjects.train``, TFs ``tfs.train``;
    - ``unseen_volume``: subjects ``subjects.unseen_volume`` (never in training), TFs ``tfs.train``;
    - ``unseen_tf``: subjects ``subjects.train``, TFs ``tfs.unseen_tf`` (never in training).

    Subject ids are ``"{family}:{seed}"`` (a procedural phantom) or ``"file:{name}"`` (a file of
    ``volumes.dir``); TF ids are ``"preset:{name}"`` or ``"random:{seed}"``. Sample ``i`` of split ``s``
    draws, in this order, a subject index, a TF index and a camera from
    ``np.random.default_rng(np.random.SeedSequence([seed, family_code, split_code, i]))``.
"""

from __future__ import annotations

import time
import zlib
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lfnet.camera import LightFieldCamera, random_camera
from lfnet.dataset.reader import SPLITS, check_pools
from lfnet.transfer import TransferFunction
from lfnet.volume import SUPPORTED_SUFFIXES, Volume, load_volume

__all__ = [
    "SPLITS",
    "SPLIT_CODES",
    "Pools",
    "SampleSpec",
    "SubjectCache",
    "build_pools",
    "family_code",
    "make_tf",
    "resample",
    "sample_rng",
    "sample_spec",
    "volume_files",
]

SPLIT_CODES = {"train": 0, "unseen_volume": 1, "unseen_tf": 2}
_CAMERA_KEYS = ("rows", "cols", "baseline", "fov_deg", "width", "height", "convergence")
_PLACEMENT_KEYS = ("r_min", "r_max", "target_jitter", "up_jitter_deg", "clip_probability", "clip_range")


def family_code(family: str) -> int:
    """A stable integer for a family name (CRC-32), so that two families never share random streams."""
    return zlib.crc32(family.encode("utf-8"))


def sample_rng(seed: int, family: str, split: str, index: int) -> np.random.Generator:
    """The random stream of sample ``index`` of ``split``: a function of its arguments only.

    >>> a = sample_rng(0, "heart", "train", 3).uniform()
    >>> a == sample_rng(0, "heart", "train", 3).uniform()
    True
    """
    if split not in SPLIT_CODES:
        raise ValueError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
    if index < 0:
        raise ValueError(f"sample index must be >= 0; got {index}")
    return np.random.default_rng(
        np.random.SeedSequence([int(seed), family_code(family), SPLIT_CODES[split], int(index)])
    )


@dataclass(frozen=True)
class Pools:
    """Subject ids and TF ids per split (see the module docstring for which split uses which pool)."""

    subjects: dict[str, list[str]]
    tfs: dict[str, list[str]]

    def to_dict(self) -> dict:
        return {
            "subjects": {k: list(v) for k, v in self.subjects.items()},
            "tfs": {k: list(v) for k, v in self.tfs.items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Pools:
        return cls({k: list(v) for k, v in d["subjects"].items()}, {k: list(v) for k, v in d["tfs"].items()})


@dataclass(frozen=True)
class SampleSpec:
    """Everything that defines one sample before rendering."""

    split: str
    index: int
    volume_id: str
    tf_id: str
    camera: LightFieldCamera


def _seeds(spec, start: int, what: str) -> list[int]:
    """A count ``n`` (→ seeds ``start … start+n−1``) or an explicit list of seeds."""
    if spec is None:
        return []
    if isinstance(spec, int | np.integer) and not isinstance(spec, bool):
        if spec < 0:
            raise ValueError(f"{what}: a count must be >= 0; got {spec}")
        return list(range(start, start + int(spec)))
    if isinstance(spec, Sequence) and not isinstance(spec, str):
        return [int(s) for s in spec]
    raise ValueError(f"{what} must be a count or a list of seeds; got {spec!r}")


def _tf_ids(spec: Mapping | None, random_start: int, what: str) -> list[str]:
    spec = spec or {}
    unknown = set(spec) - {"presets", "random"}
    if unknown:
        raise ValueError(f"{what}: unknown keys {sorted(unknown)}; expected 'presets' and 'random'")
    known = TransferFunction.presets()
    ids = []
    for name in spec.get("presets") or []:
        if name not in known:
            raise ValueError(f"{what}: unknown transfer-function preset {name!r}; known: {', '.join(known)}")
        ids.append(f"preset:{name}")
    ids += [f"random:{s}" for s in _seeds(spec.get("random"), random_start, f"{what}.random")]
    return ids


def volume_files(directory: str | Path, pattern: str = "*") -> list[Path]:
    """The volume files of a folder (sorted by name), those :func:`lfnet.volume.load_volume` can read.

    Raises:
        FileNotFoundError: when the folder does not exist.
        ValueError: when it holds no readable volume file.
    """
    d = Path(directory).expanduser()
    if not d.is_dir():
        raise FileNotFoundError(f"volumes.dir is not a folder: {d}")
    files = sorted(p for p in d.glob(pattern) if p.is_file() and p.name.lower().endswith(SUPPORTED_SUFFIXES))
    if not files:
        raise ValueError(f"volumes.dir {d} holds no volume file matching {pattern!r} ({', '.join(SUPPORTED_SUFFIXES)})")
    return files


def build_pools(
    family: str,
    family_cfg: Mapping,
    seed: int,
    files: Sequence[str] | None = None,
    unseen_fraction: float = 0.2,
    splits: Sequence[str] = SPLITS,
) -> Pools:
    """Disjoint subject and TF pools for one family.

    Args:
        family: the family's name (``heart``, ``head``, …).
        family_cfg: its config node: ``subjects.{train, unseen_volume}`` (counts or seed lists) and
            ``tfs.{train, unseen_tf}`` (``presets``: names, ``random``: a count or seed list). Counts
            allocate consecutive seeds, the unseen pool after the training pool, so the pools are disjoint.
        seed: the data set's seed (decides the file split when ``files`` is given).
        files: file names of ``volumes.dir`` (then they are the subjects, split by file).
        unseen_fraction: the share of files held out as unseen volumes (at least one each side).
        splits: the splits that will be sampled (their pools must not be empty).

    Raises:
        ValueError: for overlapping or empty pools, bad counts or unknown presets.
    """
    subj = family_cfg.get("subjects") or {}
    tfs = family_cfg.get("tfs") or {}
    if files is not None:
        names = sorted(files)
        if len(names) < 2:
            raise ValueError(f"volumes.dir must hold at least 2 files to split by file; got {len(names)}")
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), family_code(family), 99]))
        order = rng.permutation(len(names))
        n_unseen = min(max(1, round(unseen_fraction * len(names))), len(names) - 1)
        unseen = sorted(names[k] for k in order[:n_unseen])
        train = sorted(names[k] for k in order[n_unseen:])
        s_train, s_unseen = [f"file:{n}" for n in train], [f"file:{n}" for n in unseen]
    else:
        train_seeds = _seeds(subj.get("train"), 0, f"{family}.subjects.train")
        unseen_seeds = _seeds(subj.get("unseen_volume"), len(train_seeds), f"{family}.subjects.unseen_volume")
        s_train = [f"{family}:{s}" for s in train_seeds]
        s_unseen = [f"{family}:{s}" for s in unseen_seeds]
    tf_train = _tf_ids(tfs.get("train"), 0, f"{family}.tfs.train")
    n_rand = sum(1 for t in tf_train if t.startswith("random:"))
    tf_unseen = _tf_ids(tfs.get("unseen_tf"), n_rand, f"{family}.tfs.unseen_tf")
    pools = Pools(
        subjects={"train": s_train, "unseen_volume": s_unseen, "unseen_tf": list(s_train)},
        tfs={"train": tf_train, "unseen_volume": list(tf_train), "unseen_tf": tf_unseen},
    )
    check_pools(pools.to_dict())
    for split in splits:
        for kind in ("subjects", "tfs"):
            if not getattr(pools, kind)[split]:
                raise ValueError(f"{family}: the {kind} pool of split {split!r} is empty")
    return pools


def make_tf(tf_id: str) -> TransferFunction:
    """The transfer function of an id ``preset:NAME`` or ``random:SEED``."""
    kind, _, arg = tf_id.partition(":")
    if kind == "preset":
        return TransferFunction.preset(arg)
    if kind == "random":
        return TransferFunction.random(int(arg))
    raise ValueError(f"bad transfer-function id {tf_id!r}; expected 'preset:NAME' or 'random:SEED'")


def sample_spec(seed: int, family: str, split: str, index: int, pools: Pools, camera_cfg: Mapping) -> SampleSpec:
    """Draw sample ``index`` of ``split``: its subject, TF and camera (see the module docstring).

    Cameras follow the paper: the reference eye uniformly between ``r_min`` and ``r_max`` around the volume,
    looking at its centre plus a small random offset, a random up vector, and with probability
    ``clip_probability`` a clipping plane whose normal is the view direction.
    """
    rng = sample_rng(seed, family, split, index)
    subjects, tfs = pools.subjects[split], pools.tfs[split]
    volume_id = subjects[int(rng.integers(len(subjects)))]
    tf_id = tfs[int(rng.integers(len(tfs)))]
    cam_kwargs = {k: camera_cfg[k] for k in _CAMERA_KEYS if k in camera_cfg}
    placement = {k: camera_cfg[k] for k in _PLACEMENT_KEYS if k in camera_cfg}
    if "clip_range" in placement:
        placement["clip_range"] = tuple(placement["clip_range"])
    unknown = set(camera_cfg) - set(_CAMERA_KEYS) - set(_PLACEMENT_KEYS)
    if unknown:
        raise ValueError(f"unknown camera keys {sorted(unknown)}; known: {_CAMERA_KEYS + _PLACEMENT_KEYS}")
    camera = random_camera(rng, **placement, **cam_kwargs)
    return SampleSpec(split, int(index), volume_id, tf_id, camera)


def resample(vol: Volume, shape) -> Volume:
    """Trilinear resampling to ``shape`` keeping the physical box (first to last voxel centre)."""
    shape = tuple(int(s) for s in shape)
    if shape == vol.shape:
        return vol
    data = torch.nn.functional.interpolate(vol.data[None, None].double(), size=shape, mode="trilinear",
                                           align_corners=True)[0, 0]  # fmt: skip
    spacing = tuple(s * (n - 1) / (m - 1) for s, n, m in zip(vol.spacing, vol.shape, shape))
    return Volume(data.float().clamp(0, 1), spacing, vol.name, dict(vol.meta))


class SubjectCache:
    """Loads subjects by id — ``"{family}:{seed}"`` from the family's ``phantom`` (a Hydra ``_partial_``
    called with ``seed`` and the family's ``shape``) or ``"file:{name}"`` from ``volumes.dir`` (resampled to
    ``volumes.shape`` when set) — and keeps the ``capacity`` most recently used in memory.

    Attributes:
        seconds: time spent loading or generating volumes.
    """

    def __init__(self, family_cfg: Mapping, volumes_cfg: Mapping, device: str | None = None, capacity: int = 32):
        self.family_cfg, self.volumes = family_cfg, volumes_cfg
        self.capacity = max(1, int(capacity))
        self.device = torch.device(device or "cpu")
        self._cache: OrderedDict[str, Volume] = OrderedDict()
        self.seconds = 0.0

    def get(self, volume_id: str) -> Volume:
        if volume_id in self._cache:
            self._cache.move_to_end(volume_id)
            return self._cache[volume_id]
        t0 = time.perf_counter()
        vol = self._load(volume_id).to(self.device)
        self.seconds += time.perf_counter() - t0
        self._cache[volume_id] = vol
        while len(self._cache) > self.capacity:
            self._cache.popitem(last=False)
        return vol

    def _load(self, volume_id: str) -> Volume:
        from hydra.utils import instantiate

        kind, _, arg = volume_id.partition(":")
        if kind == "file":
            pct, shape = self.volumes.get("percentiles"), self.volumes.get("shape")
            vol = load_volume(Path(self.volumes["dir"]).expanduser() / arg, percentiles=tuple(pct) if pct else None)
            return resample(vol, shape) if shape else vol
        factory = instantiate(self.family_cfg["phantom"])
        vol = factory(seed=int(arg), shape=tuple(int(s) for s in self.family_cfg["shape"]))
        return Volume(vol.data, vol.spacing, name=volume_id, meta=dict(vol.meta))
