"""``precision``: the Z-buffer → disparity round-trip error of float32 and float16 depth storage (the table of
``docs/conventions.md``), over near planes and far/near ratios, and where the code switches to linear eye depth.

``python scripts/precision_table.py`` prints the table (markdown), as it always did.
"""

from __future__ import annotations

import torch

from lfnet.bench.record import figure, target
from lfnet.bench.registry import Benchmark, Measured
from lfnet.camera import LightFieldCamera
from lfnet.synthesis.disparity import DISPARITY_TOLERANCE_PX, choose_depth_path, roundtrip_disparity_error

OBJECT_DISTANCE = 2.0
OBJECT_RANGE = (1.5, 2.5)
NEAR_FACTORS = [1e-4, 1e-3, 1e-2, 0.1, 0.5, 0.7, 10.0]
FAR_RATIOS = [2.0, 10.0, 1e2, 1e3, 1e4, 1e6]
DTYPES = {"float32": torch.float32, "float16": torch.float16}


def measure(params: dict, log=print) -> Measured:
    base = dict(rows=8, cols=8, baseline=0.01, fov_deg=30.0, width=256, height=256, eye=(0, 0, 2.2))
    cells, figs = [], {}
    for name in params["dtypes"]:
        for nf in params["near_factors"]:
            for fr in params["far_ratios"]:
                near = nf * OBJECT_DISTANCE
                cam = LightFieldCamera(near=near, far=near * fr, **base)
                e = roundtrip_disparity_error(cam, DTYPES[name], OBJECT_RANGE)
                path = choose_depth_path(cam, DTYPES[name], OBJECT_RANGE, warn=False)
                lin = None if path == "zbuffer" else roundtrip_disparity_error(cam, DTYPES[name], OBJECT_RANGE,
                                                                               path="linear")  # fmt: skip
                zb = None if e == float("inf") else e
                cells.append({"dtype": name, "near_factor": nf, "far_ratio": fr, "path": path,
                              "zbuffer_error_px": zb, "linear_error_px": lin})  # fmt: skip
                used = e if path == "zbuffer" else lin
                figs[f"{name}/near{nf:g}/far{fr:g}"] = figure(used, "px", reason="clipped")
    worst = max((c["zbuffer_error_px"] if c["path"] == "zbuffer" else c["linear_error_px"]) for c in cells)
    figs["worst_error_of_the_path_taken"] = figure(worst, "px")
    targets = [target(figs, "worst_error_of_the_path_taken", "<=", DISPARITY_TOLERANCE_PX)]
    return Measured({"cells": cells, "tolerance_px": DISPARITY_TOLERANCE_PX}, figs, targets)


def markdown(data: dict) -> str:
    """The tables of ``docs/conventions.md`` from a record's ``cells``."""
    out = []
    for name in dict.fromkeys(c["dtype"] for c in data["cells"]):
        cells = [c for c in data["cells"] if c["dtype"] == name]
        ratios = list(dict.fromkeys(c["far_ratio"] for c in cells))
        out += [f"\n**{name} storage** — max disparity error (px per grid step) of the Z-buffer path; "
                f"`L` = the code switches to linear eye depth (its error in brackets)\n",
                "| near / object distance | " + " | ".join(f"far/near {r:g}" for r in ratios) + " |",
                "|---|" + "---|" * len(ratios)]  # fmt: skip
        for nf in dict.fromkeys(c["near_factor"] for c in cells):
            row = []
            for c in (c for c in cells if c["near_factor"] == nf):
                e = c["zbuffer_error_px"]
                shown = "clipped" if e is None else f"{e:.1e}"
                row.append(shown if c["path"] == "zbuffer" else f"{shown} L ({c['linear_error_px']:.0e})")
            out.append(f"| {nf:g} | " + " | ".join(row) + " |")
    out.append(f"\nTolerance: {data['tolerance_px']} px.")
    return "\n".join(out)


def main() -> None:
    print(markdown(measure(BENCHMARK.params()).data))


BENCHMARK = Benchmark(
    name="precision",
    purpose="Z-buffer → disparity round-trip error of float32/float16 depth, and when linear depth takes over",
    sweeps="near plane 1e-4…10 × the object distance, far/near 2…1e6, float32 and float16",
    measure=measure,
    full={"dtypes": list(DTYPES), "near_factors": NEAR_FACTORS, "far_ratios": FAR_RATIOS},
    smoke={"dtypes": ["float16"], "near_factors": [1e-3, 0.5], "far_ratios": [10.0, 1e4]},
    tables=lambda record: {"conventions": markdown(record)},
    script="scripts/precision_table.py",
)
