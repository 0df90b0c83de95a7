"""The real ``lfnet-train`` Hydra configs: every group option composes and instantiates, the defaults are the
paper's training procedure (§4.3), and every experiment file holds the deltas it promises."""

from __future__ import annotations

import importlib.util

import lightning as L
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from lfnet.config.hydra import compose, conf_dir
from lfnet.learn.datamodule import LightFieldDataModule
from lfnet.learn.models import LightFieldNet
from lfnet.learn.module import LightFieldModule
from lfnet.learn.train import check_targets, instantiate_list


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (conf_dir() / group).glob("*.yaml"))


#: the learned reliability mask's model and experiments (tested below, apart from the residual networks')
RESIDUAL_MODELS = [m for m in options("model") if m != "mask"]
RESIDUAL_EXPERIMENTS = [e for e in options("experiment") if not e.startswith("mask_")]


def cfg_with(*overrides: str, out: str = "/tmp/lfnet-test-configs"):
    return compose("train", ["data.root=/nonexistent", f"out={out}", *overrides])


def test_defaults_are_the_papers_procedure_but_adam():
    """The paper's procedure except the optimiser: Adam by default (measured, docs/training.md), optim=sgd the
    paper's; the experiments do not pin one, so optim=sgd reproduces the paper's recipe for each of them."""
    cfg = cfg_with()
    check_targets(cfg)
    assert OmegaConf.to_container(cfg.model.optimizer) == {
        "_target_": "torch.optim.Adam", "_partial_": True, "lr": 1.0e-3, "weight_decay": 0.0,
    }  # fmt: skip
    assert OmegaConf.to_container(cfg_with("optim=sgd").model.optimizer) == {
        "_target_": "torch.optim.SGD", "_partial_": True, "lr": 0.1, "momentum": 0.9, "nesterov": True,
        "weight_decay": 1.0e-4,
    }  # fmt: skip
    for exp in options("experiment"):
        assert cfg_with(f"experiment={exp}").model.optimizer._target_ == "torch.optim.Adam", exp
        assert cfg_with(f"experiment={exp}", "optim=sgd").model.optimizer._target_ == "torch.optim.SGD", exp
    assert cfg.seed == 0
    assert cfg.model.scheduler._target_ == "torch.optim.lr_scheduler.CosineAnnealingWarmRestarts"
    assert cfg.trainer.gradient_clip_val == 0.4 and cfg.trainer.gradient_clip_algorithm == "norm"
    assert cfg.data.patch_size == 128 and cfg.data.patches_per_lf == 4 and list(cfg.data.gamma) == [0.4, 1.0]
    assert cfg.model.net._target_ == "lfnet.learn.models.AngularEDSR" and cfg.model.net.n_feats == 8
    assert list(cfg.model.val_splits) == ["unseen_volume", "unseen_tf"] and cfg.trainer.accelerator == "cpu"


@pytest.mark.parametrize("optim", options("optim"))
@pytest.mark.parametrize("model", RESIDUAL_MODELS)
def test_every_model_and_optimiser_instantiates(model, optim):
    cfg = cfg_with(f"model={model}", f"optim={optim}")
    module = instantiate(cfg.model)
    assert isinstance(module, LightFieldModule) and isinstance(module.net, LightFieldNet)
    assert module.grid == (8, 8)
    opt = module.configure_optimizers()
    optimizer = opt["optimizer"]
    assert type(optimizer).__name__ == {"sgd": "SGD", "adam": "Adam"}[optim]
    assert isinstance(opt["lr_scheduler"]["scheduler"], torch.optim.lr_scheduler.CosineAnnealingWarmRestarts)
    if optim == "sgd":
        assert optimizer.defaults["nesterov"] and optimizer.defaults["lr"] == 0.1
    warped = torch.rand(1, 64, 3, 4, 5)
    out = module(warped, torch.rand(1, 1, 4, 5))
    assert torch.equal(out, warped)  # zero_init_residual (and Identity): training starts from the warp


def test_data_config_instantiates_without_reading():
    dm = instantiate(cfg_with().data)
    assert isinstance(dm, LightFieldDataModule) and dm.root == "/nonexistent" and dm.train_set is None
    assert dm.pin_memory == torch.cuda.is_available()


@pytest.mark.parametrize("trainer", options("trainer"))
def test_every_trainer_config_instantiates(trainer, tmp_path):
    cfg = cfg_with(f"trainer={trainer}", out=str(tmp_path))
    overrides = {}
    if cfg.trainer.accelerator == "gpu" and not torch.cuda.is_available():
        overrides = {"accelerator": "cpu", "devices": 1}  # the GPU options, checked on a CPU-only machine
    t = instantiate(cfg.trainer, logger=False, **overrides)
    assert isinstance(t, L.Trainer) and t.gradient_clip_val == 0.4
    if trainer == "ddp":
        assert type(t.strategy).__name__ == "DDPStrategy"
        assert cfg.trainer.num_nodes == 1 and cfg.trainer.sync_batchnorm


@pytest.mark.parametrize("callbacks", options("callbacks"))
def test_every_callbacks_config_instantiates(callbacks, tmp_path):
    from lightning.pytorch.callbacks import ModelCheckpoint

    cbs = instantiate_list(cfg_with(f"callbacks={callbacks}", out=str(tmp_path)).get("callbacks"), "callbacks")
    if callbacks == "default":
        ckpts = [c for c in cbs if isinstance(c, ModelCheckpoint)]
        assert {c.monitor for c in ckpts} == {"val/unseen_volume/psnr", "val/unseen_tf/psnr", None}
        assert all(c.mode == "max" for c in ckpts if c.monitor) and any(c.save_last for c in ckpts)
        assert {c.dirpath for c in ckpts} == {str(tmp_path / "checkpoints")}
    else:
        assert cbs == []


@pytest.mark.parametrize("logger", options("logger"))
def test_every_logger_config_instantiates(logger, tmp_path):
    have_tb = importlib.util.find_spec("tensorboard") or importlib.util.find_spec("tensorboardX")
    if logger == "tensorboard" and not have_tb:
        pytest.skip("tensorboard is not installed")
    loggers = instantiate_list(cfg_with(f"logger={logger}", out=str(tmp_path)).logger, "logger")
    assert len(loggers) == 1 and loggers[0].save_dir == str(tmp_path)


def test_no_logger():
    assert cfg_with("~logger").get("logger") is None


@pytest.mark.parametrize("debug", options("debug"))
def test_every_debug_config_composes(debug):
    cfg = cfg_with(f"debug={debug}")
    check_targets(cfg)
    assert cfg.trainer.accelerator == "cpu" and cfg.data.num_workers == 0
    if debug == "fdr":
        assert cfg.trainer.fast_dev_run is True
    if debug == "overfit":
        assert cfg.trainer.overfit_batches == 1 and cfg.data.gamma is None and cfg.data.crop == "center"
        assert cfg.model.optimizer._target_ == "torch.optim.Adam" and not cfg.get("callbacks")


EXPECTED_NETS = {
    "heart_angular_edsr": ("AngularEDSR", "heart"),
    "head_angular_edsr": ("AngularEDSR", "head"),
    "head_srinivasan3d": ("Srinivasan3D", "head"),
    "head_stacked_edsr": ("StackedEDSR", "head"),
    "head_ours": ("GeometryAwareEDSR", "head"),
}


def test_the_experiments_listed_in_the_issue_exist():
    assert set(EXPECTED_NETS) <= set(options("experiment"))


@pytest.mark.parametrize("experiment", RESIDUAL_EXPERIMENTS)
def test_every_experiment_composes_for_the_small_data_set(experiment):
    cfg = compose("train", [f"experiment={experiment}"])
    check_targets(cfg)
    net, family = EXPECTED_NETS[experiment]
    assert cfg.model.net._target_ == f"lfnet.learn.models.{net}"
    assert cfg.data.root == f"data/small/{family}"
    assert cfg.data.patch_size <= 64 and cfg.trainer.max_time == "00:00:15:00"  # small: 64² views, CPU budget
    assert isinstance(instantiate(cfg.model), LightFieldModule)
    # the data root given on the command line wins over the experiment's
    assert compose("train", [f"experiment={experiment}", "data.root=/x"]).data.root == "/x"


@pytest.mark.parametrize("family", ["head", "heart"])
def test_the_mask_experiments_compose_and_instantiate(family):
    from lfnet.learn.mask import MaskNet
    from lfnet.learn.mask_module import MaskDataModule, MaskModule

    cfg = compose("train", [f"experiment=mask_{family}"])
    check_targets(cfg)
    assert cfg.data.root == f"data/small/{family}" and cfg.data.disp_scale == cfg.model.net.disp_scale
    module = instantiate(cfg.model)
    assert isinstance(module, MaskModule) and isinstance(module.net, MaskNet) and module.grid == (8, 8)
    opt = module.configure_optimizers()
    assert type(opt["optimizer"]).__name__ == "Adam" and opt["optimizer"].defaults["lr"] == 3.0e-3
    dm = instantiate(compose("train", [f"experiment=mask_{family}", "data.root=/x"]).data)
    assert isinstance(dm, MaskDataModule) and dm.root == "/x" and dm.train_set is None
    sgd = instantiate(compose("train", [f"experiment=mask_{family}", "optim=sgd"]).model).configure_optimizers()
    assert type(sgd["optimizer"]).__name__ == "SGD"
