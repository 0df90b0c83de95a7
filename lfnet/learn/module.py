"""The LightningModule that trains a residual light-field network (paper §3.4, §4.3).

It wires; it does not build: the network, the optimiser and the scheduler come from Hydra (``model.net`` with a
``_target_``, ``model.optimizer`` / ``model.scheduler`` with ``_partial_: true``).

Loss: per-pixel MSE between ``apply_residual(warped, net(warped, disparity))`` and the ground truth, over every
view (the paper includes the reference view; ``loss_on_reference=false`` leaves it out). Validation metrics
follow the project's metric conventions (:mod:`lfnet.metrics`): PSNR and SSIM per view, the mean over the
views of a light field *excluding the reference view*, then the mean over light fields.

Logged names: ``train/loss``; per validation split ``val/{split}/psnr``, ``val/{split}/ssim``,
``val/{split}/psnr_warp`` (warping alone, so the CNN's gain shows) and ``val/{split}/residual_abs`` (mean
``|residual|`` off the reference view: it falling to ~0 is the collapse the paper reports); and
``val/psnr``, ``val/ssim``, the means over the splits.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import lightning as L
import torch
from torch import nn
from torchmetrics import MeanMetric

from lfnet.learn.models import apply_residual, use_channels_last, zero_last_conv
from lfnet.metrics import psnr, ssim, summarise

__all__ = ["VAL_METRICS", "LightFieldModule", "per_lightfield_mean"]

VAL_METRICS = ("psnr", "ssim", "psnr_warp", "residual_abs")


def per_lightfield_mean(per_view: torch.Tensor, reference_view: torch.Tensor) -> torch.Tensor:
    """Mean over the views of each light field, excluding its reference view and non-finite values.

    The light-field mean of :func:`lfnet.metrics.summarise` (the project's metric convention), per batch row.

    Args:
        per_view: ``[B, V]`` scores (e.g. PSNR, ``inf`` for a view reproduced exactly).
        reference_view: ``[B]`` view index to leave out.

    Returns:
        ``[B]`` float64; ``nan`` for a light field without a finite score.

    >>> per_lightfield_mean(torch.tensor([[1.0, 9.0, 3.0]]), torch.tensor([1])).tolist()
    [2.0]
    """
    means = [summarise(v, exclude=int(r)).mean for v, r in zip(per_view.detach().cpu(), reference_view.tolist())]
    return torch.tensor(means, dtype=torch.float64, device=per_view.device)


class NetworkModule:
    """What the Lightning modules that train ``self.net`` share: the network's Hydra config stored as
    hyper-parameter ``net`` (how checkpoints rebuild it: :func:`lfnet.learn.models.load_network`,
    :func:`lfnet.learn.mask.load_mask`), the network's grid, the optimiser (and scheduler) built from
    ``optimizer_factory`` / ``scheduler_factory`` / ``scheduler_interval``, and the validation log of
    ``val_splits`` × ``val_metrics``."""

    def configure_optimizers(self):
        """The configured optimiser over the network's parameters, and the scheduler if one is set."""
        if self.optimizer_factory is None:
            raise ValueError("no optimizer configured (model.optimizer is null): this module cannot train")
        optimizer = self.optimizer_factory(params=self.net.parameters())
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer=optimizer)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": self.scheduler_interval}}

    def record_net_config(self, net_config: Mapping) -> None:
        """Store the network's Hydra config (plain containers) as hyper-parameter ``net``."""
        from omegaconf import OmegaConf

        cfg = OmegaConf.to_container(OmegaConf.create(dict(net_config)), resolve=True)
        if "_target_" not in cfg:
            raise ValueError(f"the network config needs a _target_; got keys {sorted(cfg)}")
        self.hparams["net"] = cfg

    @property
    def grid(self) -> tuple[int, int]:
        """The network's ``(rows, cols)``."""
        return tuple(self.net.grid)

    def log_val_metrics(self, averaged: Sequence[str]) -> None:
        """Log every split's metrics (``self.val_metrics[split][name]``, torchmetrics) as ``val/{split}/{name}``,
        PSNR on the progress bar, then the mean over the splits of each name in ``averaged`` as ``val/{name}``;
        the metrics are reset."""
        means: dict[str, list[torch.Tensor]] = {name: [] for name in averaged}
        for split in self.val_splits:
            for name, metric in self.val_metrics[split].items():
                if metric.update_count == 0:
                    continue
                value = metric.compute()
                # already reduced over processes by the metric; sync_dist only averages equal values
                self.log(f"val/{split}/{name}", value, prog_bar=name == "psnr", sync_dist=True)
                if name in means:
                    means[name].append(value)
                metric.reset()
        for name, values in means.items():
            if values:
                self.log(f"val/{name}", torch.stack(values).mean(), sync_dist=True)


class LightFieldModule(NetworkModule, L.LightningModule):
    """Trains ``net`` so that ``clamp(warped + net(warped, disparity), 0, 1)`` matches the ray-cast views.

    Args:
        net: the residual network (an :class:`lfnet.learn.models.LightFieldNet`), or its Hydra config (a mapping with
            ``_target_``), which is then instantiated — that is how :meth:`load_from_checkpoint` rebuilds it.
        optimizer: ``params -> torch.optim.Optimizer`` (a ``_partial_`` Hydra node); ``None`` for inference.
        scheduler: ``optimizer -> LRScheduler`` or ``None``.
        scheduler_interval: ``"epoch"`` or ``"step"`` (how often the scheduler steps).
        val_splits: names of the validation loaders, in order.
        loss_on_reference: include the reference view in the training loss (the paper does).
        net_config: the network's Hydra config, saved in the checkpoint's hyper-parameters (key ``net``) so
            that :func:`lfnet.learn.models.load_network` can rebuild it; ``lfnet-train`` passes it (see
            :meth:`record_net_config`).
        channels_last: run the network's convolutions in channels-last format
            (:func:`lfnet.learn.models.use_channels_last`; 2–4× faster training on the CPU, same results).
        zero_init_residual: zero the network's output layer first, so the residual starts at exactly 0 and
            training starts from the warp rather than from a random correction of it
            (:func:`lfnet.learn.models.zero_last_conv`); ignored when loading a checkpoint's weights.

    Convention:
        Batches are dicts from :class:`lfnet.learn.datamodule.LightFieldDataModule`: ``warped``/``target``
        ``[N, V, 3, h, w]``, ``disparity`` ``[N, 1, h, w]``, ``reference_view`` ``[N]``.
    """

    def __init__(
        self,
        net: nn.Module | Mapping,
        optimizer: Callable[..., torch.optim.Optimizer] | None = None,
        scheduler: Callable[..., object] | None = None,
        scheduler_interval: str = "epoch",
        val_splits: Sequence[str] = ("unseen_volume", "unseen_tf"),
        loss_on_reference: bool = True,
        net_config: Mapping | None = None,
        channels_last: bool = True,
        zero_init_residual: bool = False,
    ) -> None:
        super().__init__()
        if scheduler_interval not in ("epoch", "step"):
            raise ValueError(f"scheduler_interval must be 'epoch' or 'step'; got {scheduler_interval!r}")
        # plain values only (checkpoints load with weights_only=True); the network's config goes under "net"
        hparams = {"scheduler_interval": scheduler_interval, "val_splits": [str(s) for s in val_splits],
                   "loss_on_reference": bool(loss_on_reference), "channels_last": bool(channels_last),
                   "zero_init_residual": bool(zero_init_residual)}  # fmt: skip
        self.save_hyperparameters(hparams, logger=False)
        if isinstance(net, Mapping):
            from hydra.utils import instantiate

            net_config = net
            net = instantiate(dict(net))
        if not isinstance(net, nn.Module):
            raise ValueError(f"net must be an nn.Module or a Hydra config with _target_; got {type(net).__name__}")
        if zero_init_residual:
            zero_last_conv(net)
        self.net = use_channels_last(net) if channels_last else net
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.scheduler_interval = scheduler_interval
        self.val_splits = tuple(val_splits)
        self.loss_on_reference = bool(loss_on_reference)
        if net_config is not None:
            self.record_net_config(net_config)
        self.val_metrics = nn.ModuleDict(
            {s: nn.ModuleDict({m: MeanMetric(nan_strategy="ignore") for m in VAL_METRICS}) for s in self.val_splits}
        )

    def forward(self, warped: torch.Tensor, disparity: torch.Tensor | None = None) -> torch.Tensor:
        """The corrected light field ``[N, V, 3, h, w]`` (the network's residual applied and clamped)."""
        return apply_residual(warped, self.net(warped, disparity))

    def _step(self, batch: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        warped, target = batch["warped"], batch["target"]
        disparity = batch["disparity"] if getattr(self.net, "uses_disparity", False) else None
        residual = self.net(warped, disparity)
        pred = apply_residual(warped, residual)
        err = (pred.float() - target.float()).pow(2)  # [N, V, 3, h, w]
        if self.loss_on_reference:
            loss = err.mean()
        else:
            keep = torch.ones(err.shape[:2], dtype=err.dtype, device=err.device)
            keep[torch.arange(err.shape[0]), batch["reference_view"]] = 0.0
            loss = (err.mean(dim=(2, 3, 4)) * keep).sum() / keep.sum().clamp(min=1.0)
        return {"loss": loss, "pred": pred, "residual": residual}

    def training_step(self, batch: Mapping[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        out = self._step(batch)
        n = batch["warped"].shape[0]
        self.log("train/loss", out["loss"], on_step=True, on_epoch=False, prog_bar=True, batch_size=n)
        self.log("train/loss_epoch", out["loss"], on_step=False, on_epoch=True, batch_size=n, sync_dist=True)
        return out["loss"]

    def validation_step(self, batch: Mapping[str, torch.Tensor], batch_idx: int, dataloader_idx: int = 0) -> None:
        split = self.val_splits[dataloader_idx]
        out = self._step(batch)
        target, ref = batch["target"].float(), batch["reference_view"]
        pred = out["pred"].float()
        scores = {
            "psnr": per_lightfield_mean(psnr(pred, target), ref),
            "ssim": per_lightfield_mean(ssim(pred, target), ref),
            "psnr_warp": per_lightfield_mean(psnr(batch["warped"].float(), target), ref),
            "residual_abs": per_lightfield_mean(out["residual"].float().abs().mean(dim=(2, 3, 4)), ref),
        }
        for name, value in scores.items():
            self.val_metrics[split][name].update(value)

    def on_validation_epoch_end(self) -> None:
        self.log_val_metrics(averaged=("psnr", "ssim"))
