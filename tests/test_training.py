"""Training (issue #5): the DataModule's warped patches, the LightningModule's loss and metrics, every experiment
under fast_dev_run, overfitting one light field, resume, load_network and failing early on bad configs.

Everything runs on the tiny data set (``preset=tiny``: 8×8 views of 16²) generated once per session.
"""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from lfnet.config.hydra import compose, conf_dir, run
from lfnet.dataset.reader import LightFieldDataset
from lfnet.learn.datamodule import LightFieldDataModule, WarpedLightFields, collate_patches, crop_box
from lfnet.learn.models import AngularEDSR, Identity, Srinivasan3D, StackedEDSR, load_network, use_channels_last
from lfnet.learn.models.ours import GeometryAwareEDSR
from lfnet.learn.module import LightFieldModule, per_lightfield_mean
from lfnet.learn.train import train
from lfnet.synthesis.disparity import zbuffer_to_disparity
from lfnet.synthesis.warp import warp_light_field
from tests.tiny_data import tiny_dataset

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = sorted(p.stem for p in (conf_dir() / "experiment").glob("*.yaml"))


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tiny_dataset(tmp_path_factory)


def run_cfg(root: Path, out: Path, *overrides: str):
    return compose("train", [f"data.root={root}", f"out={out}", "trainer.enable_progress_bar=false", *overrides])


def losses(out: Path) -> list[float]:
    rows = csv.DictReader(open(next(out.glob("csv/version_0/metrics.csv"))))
    return [float(r["train/loss"]) for r in rows if r.get("train/loss")]


# ---------------------------------------------------------------- data
def test_item_is_the_warp_of_the_stored_reference(root):
    base = LightFieldDataset(root, "train")
    ds = WarpedLightFields(base, heuristic="threshold", crop="none")
    item, raw = ds[1], base[1]
    target = raw["lightfield"].float() / 255.0
    disparity = zbuffer_to_disparity(raw["depth"]["threshold"], raw["camera"]).float()
    expected = warp_light_field(target[36][None], disparity[None], (8, 8), (4, 4))[0]
    assert ds.reference_view == 36 and item["reference_view"].tolist() == [36]
    assert torch.equal(item["target"][0], target) and torch.equal(item["disparity"][0], disparity)
    assert torch.equal(item["warped"][0], expected)
    assert torch.equal(item["warped"][0, 36], target[36])  # the reference view warps to itself
    assert not torch.equal(WarpedLightFields(base, heuristic="first_hit")[1]["disparity"], item["disparity"])


def test_random_patches_share_their_place_and_gamma(root):
    base = LightFieldDataset(root, "train")
    full = WarpedLightFields(base, crop="none").warp(2)
    ds = WarpedLightFields(base, patch_size=7, patches_per_lf=4, crop="random", gamma=(0.4, 1.0))
    torch.manual_seed(3)
    item = ds[2]
    # the same draws, replayed: 4 patch positions, then one gamma for the whole light field
    torch.manual_seed(3)
    boxes = [crop_box(16, 16, 7, "random") for _ in range(4)]
    g = float(torch.empty(()).uniform_(0.4, 1.0))
    assert len(set(boxes)) > 1
    assert item["warped"].shape == (4, 64, 3, 7, 7) and item["disparity"].shape == (4, 1, 7, 7)
    for p, (y, x, h, w) in enumerate(boxes):
        crop = {k: v[..., y : y + h, x : x + w] for k, v in full.items()}
        assert torch.equal(item["disparity"][p], crop["disparity"])  # no gamma on the disparity
        torch.testing.assert_close(item["target"][p], crop["target"].pow(g), atol=1e-6, rtol=0)
        torch.testing.assert_close(item["warped"][p], crop["warped"].clamp(0, 1).pow(g), atol=1e-6, rtol=0)


def test_crop_box_and_errors(root):
    assert crop_box(16, 16, 128, "random") == (0, 0, 16, 16)  # clamped to the view
    assert crop_box(20, 30, 8, "center") == (6, 11, 8, 8)
    assert crop_box(20, 30, 8, "none") == (0, 0, 20, 30)
    base = LightFieldDataset(root, "train")
    with pytest.raises(ValueError, match="heuristic 'nope' is not in the data set"):
        WarpedLightFields(base, heuristic="nope")
    with pytest.raises(ValueError, match="gamma must be a range"):
        WarpedLightFields(base, gamma=(1.0, 0.5))
    with pytest.raises(ValueError, match="crop must be one of"):
        WarpedLightFields(base, crop="corner")
    with pytest.raises(ValueError, match="no split"):
        LightFieldDataModule(root, val_splits=["unseen_volume", "test"]).setup()


def test_datamodule_batches(root):
    dm = LightFieldDataModule(root, batch_size=2, patch_size=8, patches_per_lf=4)
    assert dm.grid == (8, 8)
    batch = next(iter(dm.train_dataloader()))
    assert batch["warped"].shape == batch["target"].shape == (8, 64, 3, 8, 8)
    assert batch["disparity"].shape == (8, 1, 8, 8) and batch["reference_view"].tolist() == [36] * 8
    vals = dm.val_dataloader()
    assert len(vals) == 2
    v = next(iter(vals[1]))  # unseen_tf: full views, no gamma
    raw = LightFieldDataset(root, "unseen_tf")[0]["lightfield"].float() / 255.0
    assert v["target"].shape == (1, 64, 3, 16, 16) and torch.equal(v["target"][0], raw)
    assert collate_patches([{"a": torch.zeros(2, 3)}, {"a": torch.ones(1, 3)}])["a"].shape == (3, 3)


# ---------------------------------------------------------------- module
def test_per_lightfield_mean_excludes_reference_and_inf():
    v = torch.tensor([[10.0, math.inf, 30.0, 50.0], [math.inf, math.inf, 1.0, math.inf]])
    assert per_lightfield_mean(v, torch.tensor([3, 2])).tolist()[0] == 20.0
    assert math.isnan(per_lightfield_mean(v, torch.tensor([3, 2])).tolist()[1])


def test_validation_metrics_exclude_reference_view():
    """Identity network: PSNR is the warp's; only the reference view is badly wrong, and it must not count."""
    module = LightFieldModule(Identity((2, 2)), val_splits=["a"])
    target = torch.full((1, 4, 3, 12, 12), 0.5)
    warped = target + 0.1  # MSE 0.01 everywhere: 20 dB
    warped[:, 3] = 1.0  # the reference view (index 3 of this batch) is far off
    batch = {"warped": warped, "target": target, "disparity": torch.zeros(1, 1, 12, 12),
             "reference_view": torch.tensor([3])}  # fmt: skip
    module.validation_step(batch, 0, 0)
    m = module.val_metrics["a"]
    assert m["psnr"].compute().item() == pytest.approx(20.0, abs=1e-4)
    assert m["psnr_warp"].compute().item() == pytest.approx(20.0, abs=1e-4)
    assert m["residual_abs"].compute().item() == 0.0
    # the training loss includes the reference view unless told not to
    assert module._step(batch)["loss"].item() > 0.02
    module.loss_on_reference = False
    assert module._step(batch)["loss"].item() == pytest.approx(0.01, rel=1e-4)


NETS = {
    "angular": lambda: AngularEDSR((3, 3)),
    "stacked": lambda: StackedEDSR((3, 3), n_resblocks=1, n_feats=16),
    "srinivasan3d": lambda: Srinivasan3D((3, 3)),
    "ours": lambda: GeometryAwareEDSR((3, 3)),
}


@pytest.mark.parametrize("make", list(NETS.values()), ids=list(NETS))
def test_channels_last_gives_the_same_network(make):
    torch.manual_seed(0)
    a = make()
    b = make()
    b.load_state_dict(a.state_dict())
    use_channels_last(use_channels_last(b))  # idempotent
    warped, disparity = torch.rand(2, 9, 3, 12, 13), torch.rand(2, 1, 12, 13)
    ra, rb = a(warped, disparity), b(warped, disparity)
    torch.testing.assert_close(ra, rb, atol=1e-5, rtol=1e-4)
    ra.square().sum().backward()
    rb.square().sum().backward()
    for (name, pa), pb in zip(a.named_parameters(), b.parameters()):
        torch.testing.assert_close(pa.grad, pb.grad, atol=1e-4, rtol=1e-3, msg=name)


@pytest.mark.parametrize("make", list(NETS.values()), ids=list(NETS))
def test_zero_init_residual_starts_from_the_warp(make):
    torch.manual_seed(0)
    module = LightFieldModule(make(), zero_init_residual=True)
    warped, disparity = torch.rand(2, 9, 3, 12, 13), torch.rand(2, 1, 12, 13)
    assert torch.equal(module.net(warped, disparity), torch.zeros_like(warped))
    loss = (module(warped, disparity) - torch.rand_like(warped)).square().mean()
    loss.backward()
    assert any(p.grad is not None and p.grad.abs().max() > 0 for p in module.net.parameters())
    with pytest.raises(ValueError, match="no convolution"):
        LightFieldModule(Identity((3, 3)), zero_init_residual=True)


# ---------------------------------------------------------------- runs
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_fast_dev_run(root, tmp_path, experiment):
    summary = train(run_cfg(root, tmp_path, f"experiment={experiment}", "debug=fdr"))
    assert summary["global_step"] == 1
    # the learned reliability mask (tests/test_mask.py) logs re-cast PSNRs instead of a residual's
    names = ("psnr", "psnr_analytic", "psnr_oracle", "psnr_warp") if experiment.startswith("mask_") else (
        "psnr", "ssim", "psnr_warp", "residual_abs")  # fmt: skip
    for split in ("unseen_volume", "unseen_tf"):
        for name in names:
            assert math.isfinite(summary["metrics"][f"val/{split}/{name}"]), (split, name)
    assert math.isfinite(summary["metrics"]["train/loss"])


def test_seed_repeats_a_run_and_another_seed_changes_it(root, tmp_path):
    """``seed`` drives Lightning's seed_everything: the same seed gives the same run, another seed another one
    (initial weights, patch positions and gammas), and the summary records which seed it was."""
    runs = [train(run_cfg(root, tmp_path / f"r{i}", "debug=fdr", f"seed={s}")) for i, s in enumerate((3, 3, 4))]
    assert [r["seed"] for r in runs] == [3, 3, 4]
    assert runs[0]["metrics"] == runs[1]["metrics"]
    assert runs[0]["metrics"]["train/loss"] != runs[2]["metrics"]["train/loss"]


def test_cli_overfits_one_light_field(root, tmp_path):
    """``lfnet-train debug=overfit``: one fixed light field, Adam; the loss must fall by at least 10×.

    Run as the console script would (a fresh process, which also gets lfnet's passive OpenMP waiting: pytest's
    conftest imports torch first, and with spinning OpenMP threads this run takes twice as long).
    """
    out = tmp_path / "overfit"
    cmd = [sys.executable, "-m", "lfnet.cli.train", "debug=overfit", "model=stacked_edsr", f"data.root={root}",
           f"out={out}"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"wrote {out}" in res.stdout
    loss = losses(out)
    assert len(loss) == 150
    assert loss[-1] < loss[0] / 10, (loss[0], loss[-1])


def test_cli_bad_config_is_one_line(root, tmp_path, capsys):
    argv = ["debug=fdr", f"data.root={root}", "model.net.grid=[4,4]", f"out={tmp_path}"]
    with pytest.raises(SystemExit) as exc:
        run(train, "train", argv=argv)
    assert exc.value.code == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("error: grid mismatch") and "4x4" in err[0] and "8x8" in err[0]
    with pytest.raises(SystemExit):
        run(train, "train", argv=["model=nope", f"data.root={root}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Could not find 'model/nope'" in err[0] and "angular_edsr" in err[0]


def test_resume_and_load_network(root, tmp_path):
    first = train(run_cfg(root, tmp_path, "debug=cpu", "trainer.max_epochs=1", "trainer.limit_train_batches=2"))
    ckpts = tmp_path / "checkpoints"
    assert {p.name for p in ckpts.glob("*.ckpt")} == {"best_unseen_volume.ckpt", "best_unseen_tf.ckpt", "last.ckpt"}
    assert first["global_step"] == 2 and first["last"] == str(ckpts / "last.ckpt")
    assert set(first["best"]) == {"val/unseen_volume/psnr", "val/unseen_tf/psnr"}
    state = torch.load(ckpts / "last.ckpt", weights_only=True)["state_dict"]

    again = train(run_cfg(root, tmp_path, "debug=cpu", "trainer.max_epochs=2", "trainer.limit_train_batches=2",
                          f"resume={ckpts / 'last.ckpt'}"))  # fmt: skip
    assert again["global_step"] == 4 and again["epoch"] == 2  # continued, did not restart

    net = load_network(ckpts / "last.ckpt", channels_last=False)
    assert isinstance(net, AngularEDSR) and net.grid == (8, 8) and not net.training
    resumed = torch.load(ckpts / "last.ckpt", weights_only=True)["state_dict"]
    assert not torch.equal(resumed["net.body.head.weight"], state["net.body.head.weight"])  # trained further
    torch.testing.assert_close(net.body.head.weight, resumed["net.body.head.weight"])
    x = torch.rand(1, 64, 3, 12, 12)
    with torch.no_grad():
        torch.testing.assert_close(load_network(ckpts / "last.ckpt")(x), net(x), atol=1e-5, rtol=1e-4)
    module = LightFieldModule.load_from_checkpoint(ckpts / "best_unseen_tf.ckpt")
    assert isinstance(module.net, AngularEDSR)

    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_network(tmp_path / "nope.ckpt")
    torch.save({"state_dict": {}, "hyper_parameters": {}}, tmp_path / "foreign.ckpt")
    with pytest.raises(ValueError, match="not an lfnet-train checkpoint"):
        load_network(tmp_path / "foreign.ckpt")
    with pytest.raises(FileNotFoundError, match="cannot resume"):
        train(run_cfg(root, tmp_path / "r", "debug=fdr", f"ckpt_path={tmp_path / 'nope.ckpt'}"))


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["model.net._target_=lfnet.models.NoSuchNet"], r"unknown model\.net\._target_ 'lfnet\.models\.NoSuchNet'"),
        (["model.net.grid=[4,4]"], r"grid mismatch: the network \(model\.net\.grid\) is 4x4 .* has 8x8 views"),
        (["data.heuristic=nope"], r"heuristic 'nope' is not in the data set"),
        (["data.root=null"], r"set data\.root=DIR"),
        (["model.net.n_feats=0"], r"model: need n_resblocks >= 0 and n_feats >= 1"),
    ],
    ids=["unknown-target", "grid-mismatch", "heuristic", "no-root", "bad-net-arg"],
)
def test_bad_configs_fail_before_training(root, tmp_path, overrides, match):
    with pytest.raises(ValueError, match=match):
        train(run_cfg(root, tmp_path, "debug=fdr", *overrides))
    assert not (tmp_path / "config.yaml").exists()  # written only once the trainer is about to start


@pytest.mark.slow
def test_workers_and_ddp_on_cpu(root, tmp_path):
    """Two DataLoader workers (forkserver, after numba ran here) and DDP with two CPU processes (~40 s)."""
    warp_light_field(torch.rand(1, 3, 4, 4), torch.zeros(1, 1, 4, 4), (2, 2), backend="numba")
    summary = train(run_cfg(root, tmp_path / "workers", "debug=fdr", "data.num_workers=2"))
    assert summary["global_step"] == 1
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "lfnet.cli.train", "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2",
           "trainer.max_epochs=1", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1",
           f"data.root={root}", f"out={out}", "trainer.enable_progress_bar=false"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert res.returncode == 0, res.stderr[-2000:]
    assert "GLOBAL_RANK: 1, MEMBER: 2/2" in res.stdout + res.stderr
    assert (out / "checkpoints" / "last.ckpt").is_file() and (out / "train_summary.json").is_file()


def test_missing_data_set_fails_before_training(tmp_path):
    with pytest.raises(FileNotFoundError, match="no data set at"):
        train(run_cfg(tmp_path / "missing", tmp_path, "debug=fdr"))
    assert not (tmp_path / "config.yaml").exists()
