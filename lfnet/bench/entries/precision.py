"""Print the Z-buffer → disparity round-trip error table of docs/conventions.md (markdown).

python scripts/precision_table.py
"""

from __future__ import annotations

import torch

from lfnet.camera import LightFieldCamera
from lfnet.synthesis.disparity import DISPARITY_TOLERANCE_PX, choose_depth_path, roundtrip_disparity_error

OBJECT_DISTANCE = 2.0
OBJECT_RANGE = (1.5, 2.5)
NEAR_FACTORS = [1e-4, 1e-3, 1e-2, 0.1, 0.5, 0.7, 10.0]
FAR_RATIOS = [2.0, 10.0, 1e2, 1e3, 1e4, 1e6]


def main() -> None:
    base = dict(rows=8, cols=8, baseline=0.01, fov_deg=30.0, width=256, height=256, eye=(0, 0, 2.2))
    for dtype in (torch.float32, torch.float16):
        name = str(dtype).removeprefix("torch.")
        print(
            f"\n**{name} storage** — max disparity error (px per grid step) of the Z-buffer path; "
            f"`L` = the code switches to linear eye depth (its error in brackets)\n"
        )
        print("| near / object distance | " + " | ".join(f"far/near {r:g}" for r in FAR_RATIOS) + " |")
        print("|---|" + "---|" * len(FAR_RATIOS))
        for nf in NEAR_FACTORS:
            cells = []
            for fr in FAR_RATIOS:
                near = nf * OBJECT_DISTANCE
                cam = LightFieldCamera(near=near, far=near * fr, **base)
                e = roundtrip_disparity_error(cam, dtype, OBJECT_RANGE)
                path = choose_depth_path(cam, dtype, OBJECT_RANGE, warn=False)
                if path == "zbuffer":
                    cells.append(f"{e:.1e}")
                else:
                    lin = roundtrip_disparity_error(cam, dtype, OBJECT_RANGE, path="linear")
                    shown = "clipped" if e == float("inf") else f"{e:.1e}"
                    cells.append(f"{shown} L ({lin:.0e})")
            print(f"| {nf:g} | " + " | ".join(cells) + " |")
    print(f"\nTolerance: {DISPARITY_TOLERANCE_PX} px.")


if __name__ == "__main__":
    main()
