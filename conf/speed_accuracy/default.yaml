# The speed/accuracy sweep (lfnet.evaluation.sweep.run_sweep), run by `lfnet-eval sweep=true`: one-at-a-time variations
# around `base`, timed end to end and scored against the exact ray-cast light field of each scene.
# A few minutes on 2 CPU cores. `speed_accuracy=fast` picks conf/speed_accuracy/fast.yaml instead.
out: null                     # null: {eval out}/sweep
scenes:
  - name: head_skin_front
    volume: {phantom: {_target_: data_gen.phantoms.head}, seed: 0, shape: [96, 96, 96]}
    tf: {preset: head_skin}
    camera: {direction: [0.0, 0.0, 1.0], distance: 2.2}
  - name: head_brain_oblique
    volume: {phantom: {_target_: data_gen.phantoms.head}, seed: 1, shape: [96, 96, 96]}
    tf: {preset: head_brain}
    camera: {direction: [0.6, 0.3, 0.74], distance: 2.0}
camera: {rows: 8, cols: 8, baseline: 0.006, fov_deg: 30.0}   # width/height come from each point's size
exact: {step_voxels: 0.25, early_termination: null, empty_space_skipping: true, dtype: float32}
base:                         # the configuration every axis varies around
  step_voxels: 0.5            # samples per ray = box depth / step
  early_termination: 0.99
  empty_space_skipping: true
  heuristic: two_layer
  refine_steps: 0
  cnn: none
  dtype: float32
  size: 64
  backend: auto               # numba on the CPU for float32, torch otherwise
  layers: 1
  baseline: 1
  references: 1
axes:                         # one value at a time, the rest as in base
  step_voxels: [0.25, 1.0, 2.0]
  early_termination: [null, 0.95, 0.9]
  empty_space_skipping: [false]
  heuristic: [first_hit, threshold, peak, gradient, expected]
  refine_steps: [2]
  cnn: [4x8, 16x64]
  dtype: [float16]            # the torch backend (numba runs float32 only)
  size: [128]
  recast: [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, auto]   # selective exact re-casting (lfnet.synthesis.recast)
  layers: [2, 4, 8]           # depth layers per reference ray (lfnet.render.layers; 1 = single depth)
  baseline: [2, 4, 8]         # × the camera's baseline (scored against that baseline's exact light field)
  references: [2, 4, auto]    # reference views ray-cast and blended (lfnet.synthesis.references)
oracle: [0.005, 0.01, 0.02, 0.05, 0.1, 0.2]   # re-cast the pixels with the largest true error: the best a mask can do
planner: {budgets_ms: [100, 300], targets_db: [35, 38]}   # the planner's picks (lfnet.synthesis.planner), marked on the figure
extra:                        # further points: deltas to base
  - {backend: torch}          # float32 on the torch backend: float16's like-for-like baseline
  - {step_voxels: 1.0, early_termination: 0.95}
  - {layers: 4, recast: 0.05}                 # layers with re-casting
  - {baseline: 4, layers: 4}                  # the wide baseline, single depth vs layers, with and without re-casting
  - {baseline: 4, recast: 0.05}
  - {baseline: 4, layers: 4, recast: 0.05}
  - {baseline: 8, layers: 8}
  - {baseline: 4, references: 4}              # wide baselines with several references, alone and with re-casting
  - {baseline: 4, references: 4, recast: auto}
  - {baseline: 4, references: auto}
layering: {}                  # overrides of conf/layering/default.yaml for the layer points
raycast:                      # ray-casting every view: the alternative to synthesis
  step_voxels: [0.5, 1.0, 2.0]
raycast_repeats: 2
cnns:                         # CNN sizes (untrained unless a checkpoint is given: time only)
  4x8: {_target_: lfnet.learn.models.AngularEDSR, n_resblocks: 4, n_feats: 8, act: elu}
  16x64: {_target_: lfnet.learn.models.AngularEDSR, n_resblocks: 16, n_feats: 64, act: relu}
checkpoints: {}               # CNN size -> a trained checkpoint: then its PSNR is measured on every scene
repeats: 5                    # median of at least this many calls after a warm-up ...
min_time_s: 0.5               # ... and of more for fast points, until the timed calls add up to this
cnn_repeats: 1                # CNN points (a 16x64 CNN takes seconds per call on a CPU)
st_lpips: true                # ST-LPIPS (alex) per point against the exact light field (views >= 21² px)
rule_db: 0.5                  # recommended = the fastest synthesis point within rule_db of the best PSNR
