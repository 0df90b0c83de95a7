# How `layers=K > 1` splits each reference ray into depth layers and warps them (lfnet.render.LayerSettings;
# lfnet.render.layers, lfnet.synthesis.layered_warp). K itself is the top-level `layers`.
tolerance_px: 1.0          # the disparity span one layer may hold, in pixels at the grid's largest view offset
transmittance_floor: null  # null: layers stop with the ray at early termination; e.g. 0.001: go on behind it
min_alpha: 0.001           # layers fainter than this are folded into a neighbour
warp: splat                # splat (forward, per-surface averaged) | backward (per-layer reads)
merge_px: 0.0              # splat: extra slack (pixels at the largest offset) for two fragments to be one surface
