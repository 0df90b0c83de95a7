"""The end-to-end evaluation fixtures, shared by ``test_evaluation.py`` and ``test_report.py``: a tiny data set
(``preset=tiny``, head family), a one-step-trained AngularEDSR checkpoint, and ``lfnet-eval`` run in-process with
warping, an Identity model and the checkpoint, then a minimal speed/accuracy sweep.

``tests/conftest.py`` imports the fixtures, so that each is one session fixture (a test module importing them
would define a second copy, and the session would build the data set, train and evaluate twice). What they use is
imported when they run, so that importing the conftest stays cheap (``test_ci.py`` does, in a fresh process).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from lfnet.config.hydra import compose

NET_KW = {"n_resblocks": 1, "n_feats": 4, "act": "elu"}


def _one_step_checkpoint(root: Path, path: Path) -> Path:
    """An AngularEDSR after one SGD step on one training light field, saved as ``lfnet.learn.models.load_network`` reads
    an ``lfnet-train`` checkpoint (the network's config in ``hyper_parameters.net``, weights under ``net.``)."""
    import lfnet.learn.models
    from lfnet.dataset.reader import LightFieldDataset
    from lfnet.evaluation.methods import Method, predict

    ds = LightFieldDataset(root, "train")
    item = ds[0]
    torch.manual_seed(0)
    net = lfnet.learn.models.AngularEDSR(grid=ds.grid, **NET_KW)
    warped = predict(item, [Method("w")], {}, torch.device("cpu"))["w"]["warped"][None]
    target = item["lightfield"][None].float() / 255
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    loss = torch.nn.functional.mse_loss(lfnet.learn.models.apply_residual(warped, net(warped)), target)
    loss.backward()
    opt.step()
    net_cfg = {"_target_": "lfnet.learn.models.AngularEDSR", "grid": list(ds.grid), **NET_KW}
    state = {f"net.{k}": v for k, v in net.state_dict().items()}
    torch.save({"hyper_parameters": {"net": net_cfg}, "state_dict": state}, path)
    ds.close()
    return path


def _train_checkpoint(root: Path, out: Path) -> Path | None:
    """A checkpoint from ``lfnet-train debug=fdr`` (one Lightning fast_dev_run step), or None when it fails."""
    exe = Path(sys.executable).with_name("lfnet-train")
    try:
        r = subprocess.run(
            [str(exe), "debug=fdr", f"data.root={root}", f"out={out}"], capture_output=True, text=True, timeout=120
        )
    except (OSError, subprocess.SubprocessError):
        return None
    found = sorted(out.rglob("*.ckpt"))
    return found[-1] if r.returncode == 0 and found else None


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory) -> Path:
    from data_gen.generate import generate

    out = tmp_path_factory.mktemp("tiny")
    generate(
        compose(
            "generate",
            [
                "preset=tiny",
                f"out={out}",
                "families=[head]",
                "progress=false",
                "head.samples={train: 3, unseen_volume: 2, unseen_tf: 2}",
            ],
        )
    )
    return out / "head"


@pytest.fixture(scope="session")
def trained_ckpt(tiny_data, tmp_path_factory) -> Path:
    """A one-step-trained model: from lfnet-train when it runs, else one optimiser step taken here."""
    where = tmp_path_factory.mktemp("ckpt")
    return _train_checkpoint(tiny_data, where / "train") or _one_step_checkpoint(tiny_data, where / "one_step.ckpt")


@pytest.fixture(scope="session")
def eval_run(tiny_data, trained_ckpt, tmp_path_factory) -> Path:
    from lfnet.cli.evaluate import evaluate_cmd
    from lfnet.evaluation.sweep import run_sweep

    out = tmp_path_factory.mktemp("eval")
    cfg = compose(
        "eval",
        [
            f"data.root={tiny_data}",
            f"out={out}",
            "max_samples=2",
            "timing.repeats=1",
            f"methods=[warp:two_layer,warp:threshold+refine2,model:lfnet.learn.models.Identity,ckpt:{trained_ckpt}]",
        ],
    )
    evaluate_cmd(cfg)
    sweep = compose("eval", ["speed_accuracy=fast"]).speed_accuracy
    sweep.scenes[0].volume.shape = [24, 24, 24]
    sweep.base.size, sweep.axes, sweep.raycast.step_voxels = 16, {"heuristic": ["peak"], "cnn": ["4x8"]}, [2.0]
    sweep.extra = []
    run_sweep(sweep, out / "sweep", log=lambda *a: None)
    script = Path(__file__).parents[1] / "scripts" / "residual_diagnostics.py"
    cmd = [sys.executable, str(script), str(tiny_data), str(trained_ckpt), "--max-samples", "2"]
    done = subprocess.run([*cmd, "--out", str(out / "residuals.json")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (out / "residuals.md").write_text(done.stdout)
    return out
