# lfnet-serve: explore a volume live in the browser (docs/serve.md); the scene groups are lfnet-synth's
defaults:
  - volume: head
  - camera: default
  - render: default
  - tf: default
  - synthesis: default   # heuristic, recast, layers, references, ... (conf/synthesis/default.yaml)
  - _self_

render:
  shading: true       # lit, as lfnet-synth shows it

host: 127.0.0.1       # loopback; any other address must be given explicitly (and prints a warning)
port: 8765            # 0 = a free port (the address line on stdout says which)
refine_after_ms: 150  # quiet time after the last input before the refined frame
exact_chunk: 8        # views ray-cast per step of the exact frame (new input cancels within one step)
max_clients: 8
max_pixels: 16777216  # views x width x height at most (the scene is refused above it)
recast: auto          # what the refined frame re-casts: auto | a fraction | 0 (no refined frame)
quality: 85           # JPEG quality of the frames
format: jpeg          # jpeg | png (lossless)
exact: true           # send the exact frame once the user holds still
drag_step: 1.0        # the reference cast's step (voxels) while input keeps coming (client warp); 0: full quality
warp_budget_ms: null  # the warp frame's budget (server warp): the planner picks references/layers/re-cast; null: as set
refined_budget_ms: null  # the refined frame's budget (e.g. 800): the planner's pick instead of recast's rule
display: null         # a Looking Glass device (lkg_portrait, ...): its sweep and quilt
display_view_cone: null
warmup: true          # compile the kernels before the address line, so the first frame is fast
log_level: warning    # uvicorn's

hydra:
  run:
    dir: outputs/serve/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
  job:
    chdir: false
