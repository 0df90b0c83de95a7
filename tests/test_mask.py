"""The learned reliability mask (issue #14): its features and score, the reference view never re-cast, a
checkpoint that round-trips, clear errors for a missing or wrong checkpoint, a training run whose loss falls, and
the mask in synthesise, lfnet-synth and lfnet-eval."""

from __future__ import annotations

import json

import pytest
import torch

from lfnet.config.hydra import compose
from lfnet.evaluation.methods import parse_method
from lfnet.learn.mask import FEATURES, MaskNet, load_mask, mask_features, psnr_after_recast
from lfnet.learn.mask_module import MaskModule, MaskSamples, mask_item
from lfnet.learn.train import train
from lfnet.lightfield import reference_view
from lfnet.synth import load_mask_model
from lfnet.synthesis.pipeline import synthesise
from lfnet.synthesis.recast import oracle_pixels, select_pixels
from lfnet.synthesis.warp import warp_light_field
from tests.tiny_data import tiny_dataset

from .conftest import smooth_random_volume


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tiny_dataset(tmp_path_factory)


@pytest.fixture(scope="module")
def trained(root, tmp_path_factory):
    """A few epochs of ``lfnet-train experiment=mask_head`` on the tiny data set."""
    out = tmp_path_factory.mktemp("mask_run")
    cfg = compose("train", ["experiment=mask_head", f"data.root={root}", f"out={out}", "trainer.max_epochs=3",
                            "trainer.enable_progress_bar=false", "model.net.grid=[8,8]"])  # fmt: skip
    return train(cfg), out


def inputs(grid=(3, 3), size=(12, 14), seed=0):
    g = torch.Generator().manual_seed(seed)
    H, W = size
    ref = torch.rand(3, H, W, generator=g)
    disp = torch.rand(1, H, W, generator=g) * 1.5
    disp[:, :, : W // 2] += 1.0  # a disparity jump: footprints and disocclusions
    warped = warp_light_field(ref[None], disp[None], grid=grid)[0]
    return warped, ref, disp, disp - 0.3


def test_features_and_score_have_the_right_shape():
    warped, ref, disp, front = inputs()
    feats, analytic = mask_features(warped, ref, disp, front, (3, 3))
    assert feats.shape == (9, len(FEATURES), 12, 14) and analytic.shape == (9, 12, 14)
    assert torch.isfinite(feats).all()
    score = MaskNet(grid=(3, 3)).score(warped, ref, disp, front)
    assert score.shape == (9, 12, 14) and score.dtype == torch.float32 and (score >= 0).all()


def test_an_untrained_mask_starts_from_the_analytic_ranking():
    warped, ref, disp, front = inputs()
    _, analytic = mask_features(warped, ref, disp, front, (3, 3))
    score = MaskNet(grid=(3, 3)).score(warped, ref, disp, front)
    rv = reference_view((3, 3))
    keep = torch.ones(9, dtype=torch.bool)
    keep[rv] = False
    a, s = analytic[keep].flatten(), score[keep].flatten()
    assert torch.equal(torch.argsort(a, stable=True), torch.argsort(s, stable=True))


def test_the_reference_view_scores_zero_and_is_never_selected():
    warped, ref, disp, front = inputs(grid=(3, 5))
    net = MaskNet(grid=(3, 5))
    with torch.no_grad():  # a mask that predicts a large error everywhere
        net.linear.bias.fill_(5.0)
    score = net.score(warped, ref, disp, front)
    rv = reference_view((3, 5))
    assert (score[rv] == 0).all() and (score[torch.arange(15) != rv] > 0).all()
    H, W = score.shape[1:]
    for recast in (0.05, 1.0, "auto"):
        flat = select_pixels(score, recast, rv)
        assert not ((flat // (H * W)) == rv).any()
    assert select_pixels(score, 1.0, rv).numel() == 14 * H * W


def test_the_mask_rejects_another_grid():
    warped, ref, disp, front = inputs()
    with pytest.raises(ValueError, match="grid"):
        MaskNet(grid=(8, 8)).score(warped, ref, disp, front, grid=(3, 3))


def test_psnr_after_recast_grows_with_the_oracle_budget():
    warped = inputs()[0]
    truth = (warped + 0.05 * torch.randn_like(warped)).clamp(0, 1)
    rv = reference_view((3, 3))
    truth[rv] = warped[rv]
    none = psnr_after_recast(warped, truth, torch.empty(0, dtype=torch.int64), rv)
    some = psnr_after_recast(warped, truth, oracle_pixels(warped, truth, 0.1, rv), rv)
    assert some > none
    assert psnr_after_recast(warped, truth, oracle_pixels(warped, truth, 0.3, rv), rv) > some


def test_mask_items_from_the_data_set(root):
    from lfnet.dataset.reader import open_dataset

    split = open_dataset(root)["train"]
    it = mask_item(split, 0)
    V = 64
    assert it["features"].shape == (V, len(FEATURES), 16, 16) and it["error"].shape == (V, 16, 16)
    assert (it["error"][it["reference_view"]] == 0).all()
    train_item = MaskSamples(split, views_per_lf=5, patch_size=8)[1]
    assert train_item["features"].shape == (5, len(FEATURES), 8, 8) and train_item["error"].shape == (5, 8, 8)


def test_a_few_steps_on_one_batch_lower_the_loss(root):
    from lfnet.dataset.reader import open_dataset

    torch.manual_seed(0)
    split = open_dataset(root)["train"]
    batch = MaskSamples(split, views_per_lf=16)[0]
    for loss in ("poisson", "log_mse"):
        module = MaskModule(MaskNet(grid=(8, 8), n_feats=8, n_layers=3), loss=loss)
        opt = torch.optim.Adam(module.net.parameters(), lr=3e-3)
        first = None
        for _ in range(40):
            value = module.loss(module.net(batch["features"]), batch["error"])
            first = float(value.detach()) if first is None else first
            opt.zero_grad()
            value.backward()
            opt.step()
        assert float(value.detach()) < first - 0.05 * abs(first), loss


def test_training_through_lfnet_train_and_the_checkpoint_round_trip(trained, root):
    summary, out = trained
    assert summary["global_step"] > 0
    for split in ("unseen_volume", "unseen_tf"):
        for name in ("psnr", "psnr_analytic", "psnr_oracle", "psnr_warp"):
            assert torch.isfinite(torch.tensor(summary["metrics"][f"val/{split}/{name}"]))
        assert summary["metrics"][f"val/{split}/psnr_oracle"] >= summary["metrics"][f"val/{split}/psnr"] - 1e-6
    path = out / "checkpoints" / "last.ckpt"
    net = load_mask(path)
    ckpt = torch.load(path, weights_only=True)
    state = {k[4:]: v for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
    for k, v in net.state_dict().items():
        torch.testing.assert_close(v, state[k])
    module = MaskModule.load_from_checkpoint(path, weights_only=True)
    from lfnet.dataset.reader import open_dataset

    it = mask_item(open_dataset(root)["unseen_tf"], 0, disp_scale=net.disp_scale)
    with torch.no_grad():
        torch.testing.assert_close(net(it["features"]), module.net(it["features"]))


def test_mask_learned_without_or_with_a_wrong_checkpoint_fails_clearly(tmp_path, root):
    with pytest.raises(ValueError, match="mask=learned needs mask_checkpoint=PATH"):
        load_mask_model({"mask": "learned", "recast": 0.05})
    with pytest.raises(ValueError, match="set recast"):
        load_mask_model({"mask": "learned", "recast": 0, "mask_checkpoint": "x.ckpt"})
    with pytest.raises(ValueError, match="mask=analytic"):
        load_mask_model({"mask": "analytic", "mask_checkpoint": "x.ckpt"})
    with pytest.raises(ValueError, match="mask must be one of"):
        load_mask_model({"mask": "oracle"})
    assert load_mask_model({"mask": "analytic", "recast": 0.05}) is None
    with pytest.raises(FileNotFoundError):
        load_mask_model({"mask": "learned", "recast": 0.05, "mask_checkpoint": str(tmp_path / "none.ckpt")})
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="cannot be read as a checkpoint"):
        load_mask_model({"mask": "learned", "recast": 0.05, "mask_checkpoint": str(junk)})
    # a residual network's checkpoint is not a mask
    res_out = tmp_path / "res"
    train(compose("train", [f"data.root={root}", f"out={res_out}", "debug=fdr"]))
    with pytest.raises(ValueError, match="not a learned reliability mask"):
        load_mask_model({"mask": "learned", "recast": 0.05, "mask_checkpoint": str(res_out / "checkpoints/last.ckpt")})


def test_lfnet_synth_with_a_learned_mask(trained, tmp_path):
    from lfnet.cli.synth import synth

    _, out = trained
    ckpt = out / "checkpoints" / "last.ckpt"
    cfg = compose("synth", ["volume.shape=[24,24,24]", "camera.width=24", "camera.height=20", f"out={tmp_path}",
                            "recast=0.05", "mask=learned", f"mask_checkpoint={ckpt}", "gif=false"])  # fmt: skip
    synth(cfg)
    t = json.loads((tmp_path / "timings.json").read_text())
    assert t["recast_fraction"] == pytest.approx(0.05, abs=1 / (63 * 24 * 20))
    with pytest.raises(ValueError, match="not a residual network"):
        synth(compose("synth", ["volume.shape=[24,24,24]", f"out={tmp_path}", f"checkpoint={ckpt}"]))
    with pytest.raises(ValueError, match="8, 8\\) grid"):
        synth(compose("synth", ["volume.shape=[24,24,24]", "camera.rows=3", "camera.cols=3", f"out={tmp_path}",
                                "recast=0.05", "mask=learned", f"mask_checkpoint={ckpt}"]))  # fmt: skip


def test_synthesise_ranks_by_the_mask_model(peaked_tf):
    from lfnet.camera import LightFieldCamera

    cam = LightFieldCamera(rows=3, cols=3, width=20, height=16)
    vol = smooth_random_volume()

    class Fixed:  # scores one pixel of one view above everything else
        def score(self, warped, reference, disparity, front, grid):
            s = torch.zeros(warped.shape[0], *warped.shape[2:])
            s[0, 3, 4] = 1.0
            return s

    res = synthesise(vol, peaked_tf, cam, recast=1 / (8 * 20 * 16), mask_model=Fixed())
    assert res.recast_pixels.tolist() == [3 * 20 + 4]


def test_eval_method_with_a_learned_mask(trained):
    _, out = trained
    ckpt = str(out / "checkpoints" / "last.ckpt")
    m = parse_method("warp:two_layer+recast0.05+learnedmask", mask_checkpoint=ckpt)
    assert m.mask_checkpoint == ckpt and m.recast == 0.05
    with pytest.raises(ValueError, match="needs mask_checkpoint"):
        parse_method("warp:two_layer+recast0.05+learnedmask")
    with pytest.raises(ValueError, match="add \\+recastF"):
        parse_method("warp:two_layer+learnedmask", mask_checkpoint=ckpt)


def test_eval_predict_recasts_where_the_learned_mask_says(trained, root):
    from data_gen.scenes import dataset_scene
    from lfnet.dataset.reader import open_dataset
    from lfnet.evaluation.methods import predict

    _, out = trained
    ckpt = str(out / "checkpoints" / "last.ckpt")
    ds = open_dataset(root)["unseen_volume"]
    item = ds[0]
    m = parse_method("warp:two_layer+recast0.1+learnedmask", mask_checkpoint=ckpt)
    res = predict(item, [m], {}, torch.device("cpu"), dataset_scene(ds.manifest, item, {}))[m.name]
    it = mask_item(ds, 0, disp_scale=load_mask(ckpt).disp_scale)
    score = load_mask(ckpt).score(it["warped"], it["target"][it["reference_view"]], *_disparities(item))
    flat = select_pixels(score, 0.1, it["reference_view"])
    changed = (res["out"] != res["warped"]).any(dim=1).flatten().nonzero()[:, 0]
    assert set(changed.tolist()) <= set(flat.tolist()) and len(changed) > 0


def _disparities(item):
    from lfnet.synthesis.disparity import zbuffer_to_disparity

    cam = item["camera"]
    d = zbuffer_to_disparity(item["depth"]["two_layer"], cam).float()
    return d, zbuffer_to_disparity(item["depth"]["first_hit"], cam).float()
