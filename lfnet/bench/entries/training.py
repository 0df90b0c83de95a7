"""``training``: training and inference speed of every network config (the ``## Training`` table of docs/benchmarks.md).

For each ``conf/model/*.yaml`` network (as configured there, 8×8 grid):

- ``params``: parameter count;
- ``fwd_ms_{S}``: inference time per light field (batch 1, no grad, full 8×8×S² light field), median, with
  channels-last convolutions as ``lfnet-train`` and ``load_network`` use them (``…_nchw``: without);
- ``step_s_{S}``: one optimiser step (forward, backward, clip, SGD) on one full 8×8×S² light field, median;
- ``e2e_steps_per_s``: steps/s of the real ``lfnet-train`` loop (DataModule warping on the fly, Lightning,
  the ``small`` experiment settings: 2 light fields × 4 patches of 32² per step), when ``--data`` is given.

    .venv/bin/python scripts/bench_training.py --data /tmp/small/head --sizes 128 256 --out bench_training.json

Every time is a median of the warm repeats that fit the ``--budget`` (:func:`lfnet.bench.timing.time_budget`).
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from lfnet.bench.markdown import cell, table
from lfnet.bench.record import figure
from lfnet.bench.registry import Benchmark, Measured
from lfnet.bench.run import run_to_file
from lfnet.bench.timing import Timing, time_budget
from lfnet.config.hydra import compose
from lfnet.learn.models import apply_residual

MODELS = ["angular_edsr", "stacked_edsr", "srinivasan3d", "c3d", "ours", "identity"]


def _bench_size(net, nchw, s: int, budget_s: float, train: bool) -> dict:
    g = torch.Generator().manual_seed(0)
    warped = torch.rand(1, 64, 3, s, s, generator=g)
    disparity = torch.rand(1, 1, s, s, generator=g) * 2 - 1
    target = torch.rand(1, 64, 3, s, s, generator=g)
    out = {}
    net.eval()
    nchw.eval()
    with torch.no_grad():
        out[f"fwd_ms_{s}"] = time_budget(lambda: net(warped, disparity), budget_s, 5)
        out[f"fwd_ms_{s}_nchw"] = time_budget(lambda: nchw(warped, disparity), budget_s, 5)
    if not train:
        return out
    net.train()
    opt = torch.optim.SGD(net.parameters(), lr=1e-3, momentum=0.9, nesterov=True, weight_decay=1e-4)

    def step():
        loss = (apply_residual(warped, net(warped, disparity)) - target).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 0.4)
        opt.step()

    out[f"step_s_{s}"] = time_budget(step, budget_s, 3).scaled(1e-3)
    return out


def bench_network(name: str, sizes: list[int], budget_s: float) -> dict:
    from hydra.utils import instantiate

    from lfnet.learn.models import use_channels_last

    cfg = compose("train", [f"model={name}", "data.root=unused"])
    net = instantiate(cfg.model.net)
    nchw = instantiate(cfg.model.net)
    nchw.load_state_dict(net.state_dict())
    use_channels_last(net)  # as lfnet-train and load_network run it on the CPU
    out: dict = {"model": name, "target": cfg.model.net._target_, "params": sum(p.numel() for p in net.parameters())}
    for s in sizes:
        out.update(_bench_size(net, nchw, s, budget_s, train=name != "identity"))
    return out


def bench_e2e(name: str, data: str, steps: int) -> float:
    """Steps/s of ``lfnet-train`` itself (Lightning + DataModule), after a warm-up of 2 steps."""
    import lightning as L

    cfg = compose("train", [f"model={name}", f"data.root={data}", "data.patch_size=32", "data.batch_size=2",
                            "out=/tmp/lfnet_bench_e2e", "~logger", "callbacks=none"])  # fmt: skip
    from hydra.utils import instantiate

    dm = instantiate(cfg.data)
    model = instantiate(cfg.model)

    class Clock(L.Callback):
        def __init__(self):
            self.t = []

        def on_train_batch_end(self, *args):
            self.t.append(time.perf_counter())

    clock = Clock()
    trainer = L.Trainer(accelerator="cpu", max_steps=steps + 2, limit_val_batches=0, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        gradient_clip_val=0.4, callbacks=[clock])  # fmt: skip
    trainer.fit(model, datamodule=dm)
    dt = clock.t[-1] - clock.t[1]
    return (len(clock.t) - 2) / dt


def measure(params: dict, log=print) -> Measured:
    rows, figs = [], {}
    for name in params["models"]:
        row = bench_network(name, params["sizes"], params["budget"])
        for k, v in list(row.items()):
            if isinstance(v, Timing):
                figs[f"{name}/{k}"] = figure(v, "s" if k.startswith("step_s") else "ms")
                row[k] = v.median
        figs[f"{name}/params"] = figure(row["params"], "")
        if params["data"] and name != "identity":
            row["e2e_steps_per_s"] = bench_e2e(name, params["data"], params["e2e_steps"])
            figs[f"{name}/e2e_steps_per_s"] = figure(row["e2e_steps_per_s"], "steps/s")
        log(json.dumps(row))
        rows.append(row)
    import os

    info = {"threads": torch.get_num_threads(), "torch": torch.__version__, "load_avg": os.getloadavg(), "rows": rows}
    return Measured(info, figs, [])


FULL = {"models": MODELS, "sizes": [128, 256], "data": None, "e2e_steps": 8, "budget": 6.0}


def models_table(record: dict) -> str:
    """Per network config: parameters, forward ms (channels-last, NCHW in brackets) and optimiser steps/s per size
    (the Training table of docs/benchmarks.md; the loop's steps/s when the run had ``data``)."""
    sizes = record["settings"].get("sizes", [128, 256])
    loop = any(r.get("e2e_steps_per_s") is not None for r in record["rows"])
    header = ["model config", "parameters", *[f"forward {n}² (NCHW)" for n in sizes], *[f"steps/s {n}²" for n in sizes]]
    header += ["`small` loop steps/s"] if loop else []
    rows = []
    for r in record["rows"]:
        cells = [f"`{r['model']}`", cell(r["params"], "{:,.0f}")]
        cells += [
            f"{cell(r.get(f'fwd_ms_{n}'), '{:,.0f}')} ({cell(r.get(f'fwd_ms_{n}_nchw'), '{:,.0f}')})" for n in sizes
        ]
        cells += [cell(1.0 / r[f"step_s_{n}"] if r.get(f"step_s_{n}") else None, "{:.2f}") for n in sizes]
        cells += [cell(r.get("e2e_steps_per_s"))] if loop else []
        rows.append(cells)
    return table(header, "l" + "r" * (len(header) - 1), rows)


BENCHMARK = Benchmark(
    name="training",
    purpose="training and inference speed of every network config (the Training table of docs/benchmarks.md)",
    sweeps="every conf/model network, 8×8 light fields of 128² and 256²; the lfnet-train loop with --data",
    measure=measure,
    full=FULL,
    smoke={"models": ["angular_edsr", "identity"], "sizes": [16], "data": None, "e2e_steps": 2, "budget": 0.1},
    tables=lambda record: {"models": models_table(record)},
    script="scripts/bench_training.py",
)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*", default=MODELS)
    ap.add_argument("--sizes", nargs="*", type=int, default=FULL["sizes"])
    ap.add_argument("--data", default=None, help="a data set with 64² views for the end-to-end steps/s")
    ap.add_argument("--e2e-steps", type=int, default=FULL["e2e_steps"])
    ap.add_argument("--budget", type=float, default=FULL["budget"], help="seconds per measurement after warm-up")
    ap.add_argument("--out", default="bench_training.json")
    args = vars(ap.parse_args(argv))
    out = args.pop("out")
    run_to_file(BENCHMARK, args, out)
