"""``stages``: every synthesis stage timed side by side, against ray-casting every view and VTK's CPU ray caster.

Today's ``lfnet-bench`` with Hydra overrides (``conf/bench.yaml``, :func:`lfnet.evaluation.bench.run_benchmark`)
as one entry: ``overrides`` are that command's overrides; the record keeps ``bench.json``'s fields (DESIGN §4) and
adds the envelope. Figures are those of the first scene and step (``bench.json``'s top level).
"""

from __future__ import annotations

import tempfile

from lfnet.bench.record import figure, median_figure, target
from lfnet.bench.registry import Benchmark, Measured

#: the stage figures kept from bench.json's ``stages_ms``
STAGES = ("render_reference", "depth_heuristic", "disparity", "warp", "cnn", "full_render")


def measure(params: dict, log=print) -> Measured:
    from lfnet.config.hydra import compose
    from lfnet.evaluation.bench import run_benchmark

    with tempfile.TemporaryDirectory(prefix="lfnet-bench-stages-") as tmp:
        cfg = compose("bench", [*params["overrides"], f"out={tmp}"])
        result = run_benchmark(cfg)
    spread = result.get("spread_ms", {})
    figs = {f"{k}_ms": median_figure(result["stages_ms"][k], "ms") for k in STAGES}
    figs["full_render_ms"] = figure(result["stages_ms"]["full_render"], "ms", bounds=spread.get("full_render"))
    figs["synthesis_ms"] = median_figure(result["synthesis_ms"], "ms")
    figs["speedup_no_cnn"] = figure(result["speedup_no_cnn"], "x")
    figs["speedup_with_cnn"] = figure(result["speedup_with_cnn"], "x", reason="no CNN timed")
    figs["warp_ms"] = figure(result["warp_ms"], "ms", bounds=spread.get("warp_ms"))
    figs["marcher_effective_msamples_per_s"] = figure(result["marcher_effective_msamples_per_s"], "Msamples/s")
    vtk_why = result.get("vtk_error") or "vtk=false"
    for k, unit in (("vtk_view_ms", "ms"), ("vtk_lightfield_ms", "ms"), ("vtk_psnr", "dB"),
                    ("speedup_vs_vtk", "x")):  # fmt: skip
        figs[k] = figure(result.get(k), unit, reason=vtk_why)
    targets = [target(figs, "speedup_no_cnn", ">=", 5.0), target(figs, "vtk_psnr", ">=", 35.0)]
    return Measured(result, figs, targets)


SMOKE = ["only=head", "scenes.head.volume.shape=[24,24,24]", "camera.width=16", "camera.height=16", "camera.rows=3",
         "camera.cols=3", "step_voxels=[1.0]", "repeats=1", "vtk=false", "cnn=null"]  # fmt: skip

BENCHMARK = Benchmark(
    name="stages",
    purpose="every synthesis stage timed side by side, against ray-casting all views and VTK (lfnet-bench)",
    sweeps="head and heart phantoms 128³, 256² 8×8, steps 1 and ½ voxel, with and without the CNN",
    measure=measure,
    full={"overrides": []},
    smoke={"overrides": SMOKE},
    script="scripts/benchmark.py",
)
