# `speed_accuracy=fast`: a smaller sweep (one scene, 32², no large CNN) for smoke runs
defaults:
  - default
  - _self_
scenes:
  - name: head_skin_front
    volume: {phantom: {_target_: data_gen.phantoms.head}, seed: 0, shape: [48, 48, 48]}
    tf: {preset: head_skin}
    camera: {direction: [0.0, 0.0, 1.0], distance: 2.2}
base: {size: 32}
axes:
  step_voxels: [1.0]
  early_termination: [null]
  empty_space_skipping: [false]
  heuristic: [threshold]
  refine_steps: [2]
  cnn: [4x8]
  size: [48]
  dtype: []
  recast: [0.05, auto]
  layers: [4]
  baseline: [4]
  references: [2]
oracle: []          # the oracle curve: see default.yaml
planner: {budgets_ms: [50], targets_db: [30]}
extra:
  - {baseline: 4, layers: 4}
  - {baseline: 4, references: 4}
raycast: {step_voxels: [1.0]}
repeats: 1
min_time_s: 0.0
raycast_repeats: 1
