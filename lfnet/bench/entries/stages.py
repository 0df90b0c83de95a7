"""``stages``: every synthesis stage timed side by side, against ray-casting every view and VTK's CPU ray caster.

Today's ``lfnet-bench`` with Hydra overrides (``conf/bench.yaml``, :func:`lfnet.evaluation.bench.run_benchmark`)
as one entry: ``overrides`` are that command's overrides; the record keeps ``bench.json``'s fields (DESIGN §4) and
adds the envelope. Figures are those of the first scene and step (``bench.json``'s top level).
"""

from __future__ import annotations

import tempfile

from lfnet.bench.markdown import cell, table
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


def _label(key: str, row: dict) -> str:
    step = row.get("step_voxels")
    return f"{key.split('@')[0]}, {'½' if step == 0.5 else f'{step:g}'} voxel"


def _n(x, digits=1):
    return cell(x, f"{{:,.{digits}f}}")


def vtk_table(record: dict) -> str:
    """lfnet's marcher against VTK's per scene and step: one view, the 8×8 light field, their ratios, agreement."""
    header = ["scene, step", "lfnet view ms", "VTK view ms", "lfnet / VTK", "lfnet 8×8 LF ms", "VTK 8×8 LF ms",
              "lfnet / VTK", "PSNR lfnet vs VTK"]  # fmt: skip
    rows = []
    for key, r in record["scenes"].items():
        st = r["stages_ms"]
        psnr = "–" if r.get("vtk_psnr") is None else f"{r['vtk_psnr']:.1f} dB (min {r['vtk_psnr_min']:.1f})"
        rows.append([_label(key, r), _n(st["render_reference"]), _n(r.get("vtk_view_ms")),
                     _n(r.get("ratio_view_lfnet_over_vtk"), 2), _n(st["full_render"], 0),
                     _n(r.get("vtk_lightfield_ms"), 0), _n(r.get("ratio_lightfield_lfnet_over_vtk"), 2),
                     psnr])  # fmt: skip
    return table(header, "lrrrrrrr", rows)


def stage_table(record: dict) -> str:
    """The synthesis stages per scene and step (ms) and the speed-ups against ray-casting every view and VTK."""
    header = ["scene, step", "reference", "heuristic", "disparity", "warp", "synthesis", "full LF ray cast",
              "full / synthesis", "CNN", "VTK LF / synthesis"]  # fmt: skip
    rows = []
    for key, r in record["scenes"].items():
        st = r["stages_ms"]
        rows.append([_label(key, r), _n(st["render_reference"]), _n(st["depth_heuristic"]), _n(st["disparity"]),
                     _n(st["warp"]), _n(r["synthesis_ms"]), _n(st["full_render"], 0), f"{r['speedup_no_cnn']:.1f}×",
                     _n(st.get("cnn") or None, 0), cell(r.get("speedup_vs_vtk"), "{:.1f}×")])  # fmt: skip
    return table(header, "lrrrrrrrrr", rows)


SMOKE = ["only=head", "scenes.head.volume.shape=[24,24,24]", "camera.width=16", "camera.height=16", "camera.rows=3",
         "camera.cols=3", "step_voxels=[1.0]", "repeats=1", "vtk=false", "cnn=null"]  # fmt: skip

BENCHMARK = Benchmark(
    name="stages",
    purpose="every synthesis stage timed side by side, against ray-casting all views and VTK (lfnet-bench)",
    sweeps="head and heart phantoms 128³, 256² 8×8, steps 1 and ½ voxel, with and without the CNN",
    measure=measure,
    full={"overrides": []},
    smoke={"overrides": SMOKE},
    tables=lambda record: {"vtk": vtk_table(record), "stages": stage_table(record)},
    script="scripts/benchmark.py",
)
