"""``train(cfg)``: build everything a training run needs from a Hydra config and run it (``lfnet-train``).

The config is ``conf/train.yaml`` (groups ``data``, ``model``, ``optim``, ``trainer``, ``callbacks``,
``logger``, ``experiment``, ``debug``; see ``docs/training.md``). Settings that cannot work fail before the
first step, with one line naming what is wrong: an unknown ``_target_`` anywhere, a missing data set, split
or heuristic, and a network grid that differs from the data set's.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

__all__ = ["best_checkpoints", "check_targets", "instantiate_list", "run_dir", "train"]

#: ``ckpt_path`` values Lightning resolves itself
LIGHTNING_CKPT_KEYWORDS = ("last", "hpc", "registry")


def run_dir(cfg: DictConfig) -> Path:
    """The run's folder, absolute: :func:`lfnet.config.hydra.output_dir` (``out=DIR`` or the Hydra run folder),
    or ``outputs/train/<date>/<time>`` when called outside Hydra without ``out``."""
    from lfnet.config.hydra import output_dir

    out = output_dir(cfg, default="outputs/train").resolve()
    with open_dict(cfg):
        cfg.out = str(out)
    return out


def _targets(node, where: str) -> Iterable[tuple[str, str]]:
    if isinstance(node, Mapping):
        if "_target_" in node:
            yield where or "<root>", str(node["_target_"])
        for k, v in node.items():
            if k != "_target_":
                yield from _targets(v, f"{where}.{k}" if where else str(k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _targets(v, f"{where}[{i}]")


def check_targets(cfg: DictConfig, keys: Sequence[str] = ("data", "model", "trainer", "callbacks", "logger")) -> None:
    """Check that every ``_target_`` under ``keys`` can be imported.

    Raises:
        ValueError: naming the config key and the target, e.g. ``unknown model.net._target_ 'lfnet.learn.models.X'``.
    """
    import logging

    from hydra.utils import get_object

    hydra_log = logging.getLogger("hydra.utils")  # get_object logs a multi-line error before raising
    for key in keys:
        node = OmegaConf.to_container(cfg[key], resolve=False) if cfg.get(key) is not None else None
        for where, target in _targets(node, key):
            disabled, hydra_log.disabled = hydra_log.disabled, True
            try:
                get_object(target)
            except Exception as exc:
                reason = " ".join(line.strip() for line in str(exc).splitlines() if line.strip()) or repr(exc)
                raise ValueError(f"unknown {where}._target_ {target!r}: {reason}") from None
            finally:
                hydra_log.disabled = disabled


def _instantiate(node, where: str, **kwargs):
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        return instantiate(node, **kwargs)
    except InstantiationException as exc:
        cause = exc.__cause__ or exc
        if isinstance(cause, ValueError):
            raise ValueError(f"{where}: {cause}") from exc
        raise ValueError(f"cannot build {where}: {type(cause).__name__}: {cause}") from exc


def instantiate_list(node: DictConfig | None, where: str) -> list:
    """Instantiate every entry of a mapping of ``_target_`` nodes (``callbacks``, ``logger``); lists are flattened.

    Entries that are ``null`` are skipped, so an experiment can drop one with ``callbacks.lr_monitor: null``.
    """
    out: list = []
    if node is None:
        return out
    for name, sub in node.items():
        if sub is None:
            continue
        obj = _instantiate(sub, f"{where}.{name}")
        out.extend(obj if isinstance(obj, list | tuple) else [obj])
    return out


def best_checkpoints(splits: Sequence[str], dirpath: str, metric: str = "psnr", save_top_k: int = 1) -> list:
    """One ``ModelCheckpoint`` per validation split, keeping the best ``val/{split}/{metric}`` (mode max).

    Files are ``{dirpath}/best_{split}.ckpt`` (``save_top_k > 1`` adds the epoch: ``best_{split}-e{epoch}``).
    """
    from lightning.pytorch.callbacks import ModelCheckpoint

    return [
        ModelCheckpoint(
            dirpath=dirpath,
            filename=f"best_{s}" if save_top_k == 1 else f"best_{s}-e{{epoch}}",
            monitor=f"val/{s}/{metric}",
            mode="max",
            save_top_k=save_top_k,
            auto_insert_metric_name=False,
        )
        for s in splits
    ]


def _quiet_duplicate_logs() -> None:
    """Under Hydra, print Lightning's messages once: through Hydra's handlers (console and the run's log file),
    not also through the console handler the ``lightning`` package adds for itself."""
    import logging

    import lightning  # noqa: F401  (adds its handler on import)
    from hydra.core.hydra_config import HydraConfig

    if HydraConfig.initialized() and logging.getLogger().handlers:
        lg = logging.getLogger("lightning")
        for h in list(lg.handlers):
            if type(h) is logging.StreamHandler:
                lg.removeHandler(h)


def _ckpt_path(cfg: DictConfig) -> str | None:
    path = cfg.get("ckpt_path") or cfg.get("resume")
    if not path:
        return None
    path = str(path)
    if path in LIGHTNING_CKPT_KEYWORDS:
        return path
    p = Path(path).expanduser()
    if not p.is_file():
        raise FileNotFoundError(f"cannot resume: no checkpoint at {p}")
    return str(p)


def _summary(trainer, out: Path, callbacks: list) -> dict:
    from lightning.pytorch.callbacks import ModelCheckpoint

    best, last = {}, None
    for cb in callbacks:
        if not isinstance(cb, ModelCheckpoint):
            continue
        if cb.monitor and cb.best_model_path and Path(cb.best_model_path).is_file():
            score = cb.best_model_score
            best[cb.monitor] = {"path": cb.best_model_path, "score": None if score is None else float(score)}
        if cb.last_model_path and Path(cb.last_model_path).is_file():
            last = cb.last_model_path
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1}
    return {"out": str(out), "global_step": int(trainer.global_step), "epoch": int(trainer.current_epoch),
            "best": best, "last": last, "metrics": metrics}  # fmt: skip


def train(cfg: DictConfig) -> dict:
    """Train the configured network on the configured data set (see the module docstring).

    Args:
        cfg: the composed ``conf/train.yaml`` (e.g. from :func:`lfnet.config.hydra.compose`).

    Returns:
        ``{"out", "seed", "global_step", "epoch", "best": {monitor: {"path", "score"}}, "last", "metrics"}``;
        the same is written to ``{out}/train_summary.json``. ``seed`` is ``cfg.seed`` (``None``: not seeded); runs
        that differ only in it are the repeats whose spread the report shows (``docs/training.md``).

    Raises:
        ValueError: bad settings (unknown ``_target_``, grid mismatch, unknown split/heuristic, …).
        FileNotFoundError: no data set at ``data.root``, or no checkpoint to resume from.
    """
    import lightning as L
    import torch

    out = run_dir(cfg)
    _quiet_duplicate_logs()
    with open_dict(cfg):
        cfg.out = str(out)  # ${out} in the callbacks, loggers and trainer now points here
    check_targets(cfg)
    ckpt_path = _ckpt_path(cfg)
    if cfg.get("seed") is not None:
        L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    if cfg.get("matmul_precision"):
        torch.set_float32_matmul_precision(str(cfg.matmul_precision))

    datamodule = _instantiate(cfg.data, "data")
    datamodule.setup("fit")  # opens and checks the data set now, not after the trainer has started
    model = _instantiate(cfg.model, "model")
    model.record_net_config(cfg.model.net)
    (dr, dc), (nr, nc) = datamodule.grid, model.grid
    if (dr, dc) != (nr, nc):
        raise ValueError(
            f"grid mismatch: the network (model.net.grid) is {nr}x{nc} but the data set {datamodule.root} has "
            f"{dr}x{dc} views; set model.net.grid=[{dr},{dc}]"
        )
    if tuple(model.val_splits) != tuple(datamodule.val_splits):
        raise ValueError(f"model.val_splits {list(model.val_splits)} != data.val_splits {list(datamodule.val_splits)}")

    callbacks = instantiate_list(cfg.get("callbacks"), "callbacks")
    loggers = instantiate_list(cfg.get("logger"), "logger")
    trainer = _instantiate(cfg.trainer, "trainer", callbacks=callbacks, logger=loggers or False)
    if trainer.is_global_zero:
        (out / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
        n_params = sum(p.numel() for p in model.net.parameters())
        print(f"training {cfg.model.net._target_} ({n_params} parameters) on {datamodule.root} "
              f"[{datamodule.heuristic}], writing to {out}", flush=True)  # fmt: skip
    trainer.fit(model, datamodule=datamodule, ckpt_path=ckpt_path)

    summary = {"seed": None if cfg.get("seed") is None else int(cfg.seed), **_summary(trainer, out, callbacks)}
    if trainer.is_global_zero:
        (out / "train_summary.json").write_text(json.dumps(summary, indent=2))
        if summary["best"]:
            for monitor, b in summary["best"].items():
                print(f"best {monitor} = {b['score']:.3f}: {b['path']}")
        print(f"wrote {out}")
    return summary
