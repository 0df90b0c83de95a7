# lfnet-bench: time every stage side by side, and VTK's CPU ray caster on the same scenes
defaults:
  - camera: default
  - render: default
  - synthesis: default   # the synthesis options timed (conf/synthesis/default.yaml)
  - _self_

render:
  preintegrated: false   # VTK point-samples: compare like with like (pre-integration: scripts/bench_preintegration.py)

scenes:
  head:   # the head phantom with its default preset
    volume: {phantom: {_target_: data_gen.phantoms.head}, seed: 0, shape: [128, 128, 128]}
    tf: {preset: head_skin}
  heart:  # a 128³ heart phantom with a vessel preset
    volume: {phantom: {_target_: data_gen.phantoms.heart}, seed: 0, shape: [128, 128, 128]}
    tf: {preset: heart_vessels}
only: null          # a scene name to run just that one
step_voxels: [1.0, 0.5]   # sample steps (in voxels) to measure; the first one also goes in the top-level keys
repeats: 5
vtk: true           # needs the 'peer' extra (pip install -e .[peer])
cnn: lfnet.learn.models.AngularEDSR   # timed for speedup_with_cnn (untrained: timing only); null = skip
device: cpu
out: null

hydra:
  run:
    dir: outputs/bench/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
