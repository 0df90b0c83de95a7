"""Training the learned reliability mask (:mod:`lfnet.learn.mask`) with ``lfnet-train experiment=mask_head``.

Data (:class:`MaskDataModule`, the training data module with mask items): every light field of the data set is
warped with the stored Z-buffer of ``heuristic`` (as :class:`lfnet.learn.datamodule.WarpedLightFields` does),
its features are computed on the full views (:func:`lfnet.learn.mask.mask_features`, with the ``first_hit``
Z-buffer as the ray's front), and the target is the true squared colour error of the warp. Training items are
``views_per_lf`` random non-reference views (optionally a random ``patch_size`` crop of each, cut after the
features so that borders see their true neighbours); validation items are whole light fields.

Loss (:class:`MaskModule`, ``loss``): ``poisson`` (default) — the Poisson deviance with a log link,
``exp(g) − y·g`` with ``g = f − log s``, ``y = e / s`` (``s = error_scale``), whose minimiser is
``exp(f) = E[e | features]``: ranking by it re-casts the pixels with the largest *expected* error, which is what a
budget should buy; ``log_mse`` — ``(f − log(e + ε))²``, a plain regression of the log error.

Logged per validation split: ``val/{split}/psnr`` (after re-casting ``select_budget`` of the pixels ranked by
the learned mask; the checkpoints keep the best), ``psnr_analytic`` and ``psnr_oracle`` (the same budget ranked
by the analytic score and by the true error), ``psnr_warp`` (the warp alone), ``gap_closed`` (the share of the
analytic→oracle gap that the learned mask closes) and ``loss``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence

import lightning as L
import torch
from torch.utils.data import Dataset
from torchmetrics import MeanMetric

from lfnet.dataset.reader import LightFieldDataset, open_dataset
from lfnet.learn.datamodule import LightFieldDataModule, crop_box
from lfnet.learn.mask import MaskNet, mask_features, psnr_after_recast, view_error
from lfnet.learn.module import NetworkModule
from lfnet.lightfield import reference_view
from lfnet.synthesis.disparity import zbuffer_to_disparity
from lfnet.synthesis.pipeline import FRONT_HEURISTIC, warp_reference
from lfnet.synthesis.recast import oracle_pixels, select_pixels

__all__ = ["LOSSES", "MaskDataModule", "MaskModule", "MaskSamples", "mask_item"]

LOSSES = ("poisson", "log_mse")
VAL_KEYS = ("psnr", "psnr_analytic", "psnr_oracle", "psnr_warp", "gap_closed", "loss")


def mask_item(base: LightFieldDataset, index: int, heuristic: str = "two_layer", disp_scale: float = 1.0) -> dict:
    """One light field of ``base`` as the mask sees it: ``features [V, F, H, W]``, ``error [V, H, W]``,
    ``analytic [V, H, W]`` (the analytic score), ``warped``/``target [V, 3, H, W]``, ``reference_view``, and the
    ``disparity`` and ``front`` ``[1, H, W]`` it came from."""
    item = base.get(index, heuristics=sorted({heuristic, FRONT_HEURISTIC}))
    camera = item["camera"]
    target = item["lightfield"].float().div_(255.0)
    rv = camera.reference_view
    with torch.no_grad():
        warped, disp = warp_reference(target[rv][None], item["depth"][heuristic].float()[None], camera)
        front = zbuffer_to_disparity(item["depth"][FRONT_HEURISTIC].float(), camera).to(torch.float32)
        feats, analytic = mask_features(warped[0], target[rv], disp[0], front, camera.grid, disp_scale)
    return {"features": feats, "error": view_error(warped[0], target), "analytic": analytic,
            "warped": warped[0], "target": target, "reference_view": rv, "disparity": disp[0],
            "front": front}  # fmt: skip


class MaskSamples(Dataset):
    """A split as learned-mask items (module docstring).

    Args:
        base: the split.
        heuristic: the Z-buffer that drives the warp.
        views_per_lf: random non-reference views per training item; ``None``: whole light fields (validation).
        patch_size: random square crop of each training view (``None``: the full view).
        disp_scale: the mask's disparity scale (``model.net.disp_scale``).
    """

    def __init__(self, base: LightFieldDataset, heuristic: str = "two_layer", views_per_lf: int | None = 8,
                 patch_size: int | None = None, disp_scale: float = 1.0) -> None:  # fmt: skip
        for h in (heuristic, FRONT_HEURISTIC):
            if h not in base.heuristics:
                raise ValueError(f"the learned mask needs the {h!r} Z-buffer; {base.root} has {base.heuristics}")
        self.base, self.heuristic, self.disp_scale = base, heuristic, float(disp_scale)
        self.views_per_lf = None if views_per_lf is None else int(views_per_lf)
        self.patch_size = None if patch_size is None else int(patch_size)
        self.reference_view = reference_view(base.grid)

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        it = mask_item(self.base, index, self.heuristic, self.disp_scale)
        if self.views_per_lf is None:
            keys = ("features", "error", "analytic", "warped", "target")
            return {**{k: it[k][None] for k in keys}, "reference_view": torch.tensor([it["reference_view"]])}
        V, _, H, W = it["features"].shape
        others = torch.tensor([v for v in range(V) if v != self.reference_view])
        views = others[torch.randperm(len(others))[: self.views_per_lf]]
        feats, err = it["features"][views], it["error"][views]
        if self.patch_size is not None and self.patch_size < min(H, W):
            boxes = [crop_box(H, W, self.patch_size, "random") for _ in range(len(views))]
            feats = torch.stack([f[:, y : y + h, x : x + w] for f, (y, x, h, w) in zip(feats, boxes)])
            err = torch.stack([e[y : y + h, x : x + w] for e, (y, x, h, w) in zip(err, boxes)])
        return {"features": feats, "error": err}


class MaskDataModule(LightFieldDataModule):
    """:class:`lfnet.learn.datamodule.LightFieldDataModule` serving :class:`MaskSamples` (``conf/data/mask.yaml``).

    Args:
        root, heuristic, batch_size, val_batch_size, val_splits, train_split, num_workers, pin_memory,
            persistent_workers, multiprocessing_context, verify, shuffle: as there (no gamma, no refinement).
        views_per_lf: random non-reference views per training light field and step.
        patch_size: training crop of each view (``null``: full views).
        disp_scale: must equal the mask's ``model.net.disp_scale``.
    """

    def __init__(self, root: str | os.PathLike | None = None, heuristic: str = "two_layer", batch_size: int = 4,
                 val_batch_size: int = 1, views_per_lf: int = 8, patch_size: int | None = None,
                 disp_scale: float = 1.0, val_splits: Sequence[str] = ("unseen_volume", "unseen_tf"),
                 train_split: str = "train", num_workers: int = 0, pin_memory: bool | str = "auto",
                 persistent_workers: bool = True, multiprocessing_context: str | None = None,
                 verify: str = "lazy", shuffle: bool = True) -> None:  # fmt: skip
        super().__init__(root, heuristic, batch_size, val_batch_size, patch_size=patch_size, patches_per_lf=1,
                         crop="none", gamma=None, val_splits=val_splits, train_split=train_split,
                         num_workers=num_workers, pin_memory=pin_memory, persistent_workers=persistent_workers,
                         multiprocessing_context=multiprocessing_context, verify=verify, shuffle=shuffle)  # fmt: skip
        if views_per_lf < 1:
            raise ValueError(f"views_per_lf must be >= 1; got {views_per_lf}")
        self.views_per_lf = int(views_per_lf)
        self.disp_scale = float(disp_scale)

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is not None:
            return
        splits = open_dataset(self.root, verify=self.verify)
        missing = [s for s in [self.train_split, *self.val_splits] if s not in splits]
        if missing:
            raise ValueError(f"data set {self.root} has no split(s) {missing}; it has {', '.join(splits)}")
        kw = dict(heuristic=self.heuristic, disp_scale=self.disp_scale)
        self.train_set = MaskSamples(splits[self.train_split], views_per_lf=self.views_per_lf,
                                     patch_size=self.patch_size, **kw)  # fmt: skip
        self.val_sets = {s: MaskSamples(splits[s], views_per_lf=None, **kw) for s in self.val_splits}


class MaskModule(NetworkModule, L.LightningModule):
    """Trains a :class:`lfnet.learn.mask.MaskNet` (module docstring).

    Args:
        net: the mask network or its Hydra config (``_target_``).
        optimizer, scheduler, scheduler_interval: as :class:`lfnet.learn.module.LightFieldModule`.
        val_splits: names of the validation loaders, in order.
        loss: ``"poisson"`` or ``"log_mse"``.
        error_scale: ``s`` of the loss (a typical squared colour error of the warp).
        select_budget: the re-cast share at which validation compares the masks (and the checkpoints are chosen).
        net_config: the network's Hydra config, saved as hyper-parameter ``net`` (``lfnet-train`` passes it).
    """

    def __init__(
        self,
        net: MaskNet | Mapping,
        optimizer: Callable[..., torch.optim.Optimizer] | None = None,
        scheduler: Callable[..., object] | None = None,
        scheduler_interval: str = "epoch",
        val_splits: Sequence[str] = ("unseen_volume", "unseen_tf"),
        loss: str = "poisson",
        error_scale: float = 1e-3,
        select_budget: float = 0.05,
        net_config: Mapping | None = None,
    ) -> None:
        super().__init__()
        if loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}; got {loss!r}")
        if scheduler_interval not in ("epoch", "step"):
            raise ValueError(f"scheduler_interval must be 'epoch' or 'step'; got {scheduler_interval!r}")
        if not 0.0 < select_budget <= 1.0 or not error_scale > 0:
            raise ValueError(f"select_budget must be in (0, 1] and error_scale > 0; got {select_budget}, {error_scale}")
        self.save_hyperparameters({"scheduler_interval": scheduler_interval, "val_splits": [str(s) for s in val_splits],
                                   "loss": loss, "error_scale": float(error_scale),
                                   "select_budget": float(select_budget)}, logger=False)  # fmt: skip
        if isinstance(net, Mapping):
            from hydra.utils import instantiate

            net_config, net = net, instantiate(dict(net))
        if not isinstance(net, MaskNet):
            raise ValueError(f"net must be a MaskNet (lfnet.learn.mask.MaskNet); got {type(net).__name__}")
        self.net = net
        self.optimizer_factory, self.scheduler_factory = optimizer, scheduler
        self.scheduler_interval = scheduler_interval
        self.val_splits = tuple(val_splits)
        self.loss_name, self.error_scale, self.select_budget = loss, float(error_scale), float(select_budget)
        if net_config is not None:
            self.record_net_config(net_config)
        self.val_metrics = torch.nn.ModuleDict(
            {s: torch.nn.ModuleDict({k: MeanMetric(nan_strategy="ignore") for k in VAL_KEYS}) for s in self.val_splits}
        )

    def loss(self, log_pred: torch.Tensor, error: torch.Tensor) -> torch.Tensor:
        """The configured loss between the predicted ``log`` error and the true squared error (same shape)."""
        if self.loss_name == "log_mse":
            return (log_pred - torch.log(error + 0.1 * self.error_scale)).pow(2).mean()
        g = log_pred - math.log(self.error_scale)
        return (torch.exp(g) - (error / self.error_scale) * g).mean()

    def training_step(self, batch: Mapping[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        loss = self.loss(self.net(batch["features"]), batch["error"])
        n = batch["features"].shape[0]
        self.log("train/loss", loss, on_step=True, on_epoch=False, prog_bar=True, batch_size=n)
        self.log("train/loss_epoch", loss, on_step=False, on_epoch=True, batch_size=n, sync_dist=True)
        return loss

    def validation_step(self, batch: Mapping[str, torch.Tensor], batch_idx: int, dataloader_idx: int = 0) -> None:
        split = self.val_splits[dataloader_idx]
        metrics = self.val_metrics[split]
        for i in range(batch["features"].shape[0]):
            feats, err, warped, target = (batch[k][i] for k in ("features", "error", "warped", "target"))
            rv = int(batch["reference_view"][i])
            log_pred = self.net(feats)
            keep = torch.ones(feats.shape[0], dtype=torch.bool)
            keep[rv] = False
            learned = log_pred.detach().float().exp().cpu()
            b = self.select_budget
            p = {
                "psnr": psnr_after_recast(warped, target, select_pixels(learned, b, rv), rv),
                "psnr_analytic": psnr_after_recast(warped, target, select_pixels(batch["analytic"][i], b, rv), rv),
                "psnr_oracle": psnr_after_recast(warped, target, oracle_pixels(warped, target, b, rv), rv),
                "psnr_warp": psnr_after_recast(warped, target, torch.empty(0, dtype=torch.int64), rv),
            }
            gap = p["psnr_oracle"] - p["psnr_analytic"]
            p["gap_closed"] = (p["psnr"] - p["psnr_analytic"]) / gap if gap > 1e-6 else float("nan")
            p["loss"] = float(self.loss(log_pred[keep], err[keep]))
            for k, v in p.items():
                metrics[k].update(torch.tensor(v, dtype=torch.float64))

    def on_validation_epoch_end(self) -> None:
        self.log_val_metrics(averaged=("psnr",))
