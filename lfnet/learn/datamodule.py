"""Training data: warped light fields made on the fly from an ``lfnet-generate`` data set.

Every item is built in the ``DataLoader`` worker (or the main process with ``num_workers=0``) from what the
data set stores — the ground-truth light field and the reference view's Z-buffer per depth heuristic — so one
data set serves every heuristic:

1. reference view ``lightfield[ref]`` as float in [0, 1]; disparity from ``depth[heuristic]`` with the sample's
   camera (paper eqs. 1–3, :func:`lfnet.synthesis.disparity.zbuffer_to_disparity`);
2. backward warp of the whole grid (:func:`lfnet.synthesis.warp.warp_light_field`, the numba CPU kernel, no grad);
3. training only: ``patches_per_lf`` crops of ``patch_size`` (the paper: 4 random 128×128 patches per light
   field per epoch), taken at the same place in the warped light field, the ground truth and the disparity —
   *after* the warp, so patch borders see the true neighbours;
4. training only: one random gamma ``g ~ U(gamma)`` per light field applied to input and target alike.

Validation uses full views, no crop, no gamma.

Convention:
    An item holds ``P`` patches (``P = patches_per_lf`` in training, 1 in validation): ``warped`` and
    ``target`` float32 ``[P, V, 3, h, w]`` in [0, 1] (view order ``i = row·cols + col``), ``disparity``
    ``[P, 1, h, w]`` in pixels per grid step, ``reference_view`` ``[P]`` (view index), ``index`` ``[P]``
    (sample within the split). :func:`collate_patches` concatenates items along that axis, so a batch of
    ``batch_size`` light fields has ``batch_size · P`` rows.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from contextlib import contextmanager

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset

from lfnet.dataset.reader import LightFieldDataset, open_dataset, read_manifest
from lfnet.lightfield import reference_index, reference_view
from lfnet.synthesis.pipeline import warp_reference

__all__ = ["CROPS", "LightFieldDataModule", "WarpedLightFields", "collate_patches", "crop_box"]

CROPS = ("random", "center", "none")


def crop_box(height: int, width: int, patch: int | None, mode: str, generator=None) -> tuple[int, int, int, int]:
    """``(top, left, h, w)`` of a square patch of side ``min(patch, height, width)``.

    Args:
        height, width: view size in pixels.
        patch: patch side; ``None`` or ``mode="none"`` gives the full view.
        mode: ``"random"`` (uniform over valid positions), ``"center"`` or ``"none"``.
        generator: optional ``torch.Generator`` for the random position.

    >>> crop_box(64, 48, 128, "center")
    (8, 0, 48, 48)
    """
    if mode not in CROPS:
        raise ValueError(f"crop must be one of {CROPS}; got {mode!r}")
    if mode == "none" or patch is None:
        return 0, 0, height, width
    s = min(int(patch), height, width)
    if mode == "center":
        return (height - s) // 2, (width - s) // 2, s, s
    top = int(torch.randint(0, height - s + 1, (1,), generator=generator))
    left = int(torch.randint(0, width - s + 1, (1,), generator=generator))
    return top, left, s, s


class WarpedLightFields(Dataset):
    """A split of a data set as (warped input, ground truth, disparity) patches; see the module docstring.

    Args:
        base: the split (:class:`lfnet.dataset.reader.LightFieldDataset`).
        heuristic: which stored Z-buffer drives the warp (``base.heuristics``).
        patch_size: side of the square patches (clamped to the view size); ``None``: full views.
        patches_per_lf: patches cut from each warped light field per item.
        crop: ``"random"``, ``"center"`` or ``"none"`` (full views).
        gamma: ``(low, high)`` of the uniform random gamma, or ``None`` for none.
        refine_steps: fixed-point refinement of the warp (0: the paper's single read).
        warp_threads: numba threads of the warp (``None``: numba's default). One by default: the warp takes
            milliseconds, and a second OpenMP pool next to torch's would compete with it for the cores.

    Raises:
        ValueError: for an unknown heuristic or bad crop/gamma settings.
    """

    def __init__(
        self,
        base: LightFieldDataset,
        heuristic: str = "two_layer",
        patch_size: int | None = None,
        patches_per_lf: int = 1,
        crop: str = "none",
        gamma: Sequence[float] | None = None,
        refine_steps: int = 0,
        warp_threads: int | None = 1,
    ) -> None:
        if heuristic not in base.heuristics:
            raise ValueError(
                f"depth heuristic {heuristic!r} is not in the data set {base.root}; it has {', '.join(base.heuristics)}"
            )
        if crop not in CROPS:
            raise ValueError(f"crop must be one of {CROPS}; got {crop!r}")
        if patches_per_lf < 1:
            raise ValueError(f"patches_per_lf must be >= 1; got {patches_per_lf}")
        if patch_size is not None and int(patch_size) < 1:
            raise ValueError(f"patch_size must be a positive number of pixels or null; got {patch_size}")
        if gamma is not None:
            lo, hi = (float(g) for g in gamma)
            if not 0.0 < lo <= hi:
                raise ValueError(f"gamma must be a range (low, high) with 0 < low <= high, or null; got {gamma}")
            gamma = (lo, hi)
        self.base = base
        self.heuristic = heuristic
        self.patch_size = None if patch_size is None else int(patch_size)
        self.patches_per_lf = int(patches_per_lf)
        self.crop = crop
        self.gamma = gamma
        self.refine_steps = int(refine_steps)
        self.warp_threads = None if warp_threads is None else int(warp_threads)
        self.grid = base.grid
        self.reference_index = reference_index(self.grid)
        self.reference_view = reference_view(self.grid)

    def __len__(self) -> int:
        return len(self.base)

    def warp(self, index: int) -> dict[str, torch.Tensor]:
        """The full-size warped light field of sample ``index``.

        Returns:
            ``{"warped": [V, 3, H, W], "target": [V, 3, H, W], "disparity": [1, H, W]}`` (float32).
        """
        item = self.base.get(index, heuristics=[self.heuristic])
        target = item["lightfield"].float().div_(255.0)  # [V, 3, H, W]
        ref = target[self.reference_view].unsqueeze(0)  # [1, 3, H, W]
        zbuffer = item["depth"][self.heuristic].float().unsqueeze(0)
        with torch.no_grad(), _numba_threads(self.warp_threads):
            warped, disparity = warp_reference(ref, zbuffer, item["camera"], self.refine_steps)
        return {"warped": warped[0], "target": target, "disparity": disparity[0]}

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        full = self.warp(index)
        _, _, h, w = full["target"].shape
        n = self.patches_per_lf if self.crop == "random" else 1
        boxes = [crop_box(h, w, self.patch_size, self.crop) for _ in range(n)]
        out = {
            key: torch.stack([t[..., y : y + ph, x : x + pw] for (y, x, ph, pw) in boxes]) for key, t in full.items()
        }
        if self.gamma is not None:
            g = float(torch.empty(()).uniform_(*self.gamma))
            out["warped"] = out["warped"].clamp_(0.0, 1.0).pow_(g)
            out["target"] = out["target"].pow_(g)
        out["reference_view"] = torch.full((n,), self.reference_view, dtype=torch.long)
        out["index"] = torch.full((n,), int(index) % len(self), dtype=torch.long)
        return out


@contextmanager
def _numba_threads(n: int | None):
    """Run the block with ``n`` numba threads (thread-local in numba; restored afterwards)."""
    if n is None:
        yield
        return
    import numba

    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(old)


def collate_patches(items: Sequence[Mapping[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Concatenate items of :class:`WarpedLightFields` along their patch axis (see the module docstring)."""
    return {key: torch.cat([it[key] for it in items]) for key in items[0]}


class LightFieldDataModule(L.LightningDataModule):
    """Training and validation loaders over an ``lfnet-generate`` data set (warps on the fly).

    Args:
        root: the data set's folder (holding ``manifest.json``; one family, e.g. ``data/small/head``).
        heuristic: depth heuristic whose Z-buffer drives the warp.
        batch_size: light fields per training batch (each gives ``patches_per_lf`` patches).
        val_batch_size: light fields per validation batch (full views).
        patch_size: training patch side in pixels (the paper: 128), clamped to the view size; ``null``: full.
        patches_per_lf: random patches per light field per epoch (the paper: 4).
        crop: training crop, ``"random"``, ``"center"`` or ``"none"``; ``center``/``none`` give one patch.
        gamma: ``[low, high]`` of the random gamma (the paper: augmentation; here U(0.4, 1.0)), ``null``: off.
        val_splits: splits validated on, in order (their names become ``val/{split}/…``).
        train_split: the split trained on.
        num_workers: ``DataLoader`` workers (warping runs there, or in the main process with 0).
        pin_memory: ``true``, ``false`` or ``"auto"`` (when CUDA is available).
        persistent_workers: keep workers alive between epochs (only with ``num_workers > 0``).
        multiprocessing_context: how workers start: ``null`` (``"forkserver"`` on POSIX), ``"spawn"``, or
            ``"fork"`` (fast, but a forked worker is killed on its first warp if this process has already run
            numba's OpenMP warp kernel).
        refine_steps: warp refinement steps (0: the paper's single read).
        warp_threads: numba threads per warp (default 1; ``null``: numba's default).
        verify: shard verification, ``"lazy"`` or ``"eager"`` (see :class:`lfnet.dataset.reader.LightFieldDataset`).
        shuffle: shuffle the training light fields.

    Nothing is read before :meth:`setup` except by :meth:`manifest` (the grid check of ``lfnet-train``).
    """

    def __init__(
        self,
        root: str | os.PathLike | None = None,
        heuristic: str = "two_layer",
        batch_size: int = 2,
        val_batch_size: int = 1,
        patch_size: int | None = 128,
        patches_per_lf: int = 4,
        crop: str = "random",
        gamma: Sequence[float] | None = (0.4, 1.0),
        val_splits: Sequence[str] = ("unseen_volume", "unseen_tf"),
        train_split: str = "train",
        num_workers: int = 0,
        pin_memory: bool | str = "auto",
        persistent_workers: bool = True,
        multiprocessing_context: str | None = None,
        refine_steps: int = 0,
        warp_threads: int | None = 1,
        verify: str = "lazy",
        shuffle: bool = True,
    ) -> None:
        super().__init__()
        if root is None or str(root) in ("", "None", "null"):
            raise ValueError("no data set given: set data.root=DIR (a folder written by lfnet-generate)")
        if batch_size < 1 or val_batch_size < 1:
            raise ValueError(f"batch sizes must be >= 1; got {batch_size}, {val_batch_size}")
        if pin_memory not in (True, False, "auto"):
            raise ValueError(f"pin_memory must be true, false or 'auto'; got {pin_memory!r}")
        self.root = os.path.expanduser(str(root))
        self.heuristic = heuristic
        self.batch_size = int(batch_size)
        self.val_batch_size = int(val_batch_size)
        self.patch_size = patch_size
        self.patches_per_lf = int(patches_per_lf)
        self.crop = crop
        self.gamma = None if gamma is None else tuple(float(g) for g in gamma)
        self.val_splits = tuple(str(s) for s in val_splits)
        self.train_split = train_split
        self.num_workers = int(num_workers)
        self.pin_memory = torch.cuda.is_available() if pin_memory == "auto" else bool(pin_memory)
        self.persistent_workers = bool(persistent_workers) and self.num_workers > 0
        # fork is unsafe once numba's OpenMP pool has run in this process (the child is terminated on its first
        # warp), so workers start from a clean forkserver unless told otherwise
        ctx = multiprocessing_context or ("forkserver" if os.name == "posix" else None)
        self.multiprocessing_context = ctx if self.num_workers > 0 else None
        self.refine_steps = int(refine_steps)
        self.warp_threads = warp_threads
        self.verify = verify
        self.shuffle = bool(shuffle)
        self.train_set: WarpedLightFields | None = None
        self.val_sets: dict[str, WarpedLightFields] = {}
        self._manifest: dict | None = None

    def manifest(self) -> dict:
        """The data set's validated manifest (read once)."""
        if self._manifest is None:
            self._manifest = read_manifest(self.root)
        return self._manifest

    @property
    def grid(self) -> tuple[int, int]:
        """``(rows, cols)`` of the data set."""
        return tuple(int(g) for g in self.manifest()["grid"])

    def setup(self, stage: str | None = None) -> None:
        """Open the splits and check the settings against the data set (idempotent).

        Raises:
            FileNotFoundError: no data set at ``root``.
            ValueError: a split, heuristic or crop setting that the data set cannot serve.
        """
        if self.train_set is not None:
            return
        splits = open_dataset(self.root, verify=self.verify)
        wanted = [self.train_split, *self.val_splits]
        missing = [s for s in wanted if s not in splits]
        if missing:
            raise ValueError(f"data set {self.root} has no split(s) {missing}; it has {', '.join(splits)}")
        common = dict(heuristic=self.heuristic, refine_steps=self.refine_steps, warp_threads=self.warp_threads)
        self.train_set = WarpedLightFields(
            splits[self.train_split], patch_size=self.patch_size, patches_per_lf=self.patches_per_lf,
            crop=self.crop, gamma=self.gamma, **common,
        )  # fmt: skip
        self.val_sets = {s: WarpedLightFields(splits[s], crop="none", **common) for s in self.val_splits}

    def _loader(self, dataset: Dataset, batch_size: int, shuffle: bool) -> DataLoader:
        return DataLoader(
            dataset,
            batch_size=batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers,
            multiprocessing_context=self.multiprocessing_context,
            collate_fn=collate_patches,
        )

    def train_dataloader(self) -> DataLoader:
        """Batches of ``batch_size · patches_per_lf`` training patches."""
        self.setup("fit")
        return self._loader(self.train_set, self.batch_size, self.shuffle)

    def val_dataloader(self) -> list[DataLoader]:
        """One loader of full light fields per validation split, in ``val_splits`` order."""
        self.setup("validate")
        return [self._loader(self.val_sets[s], self.val_batch_size, False) for s in self.val_splits]
