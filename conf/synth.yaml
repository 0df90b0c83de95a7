# lfnet-synth: synthesise one light field from one ray-cast view (the project's main job)
defaults:
  - volume: head
  - camera: default
  - render: default
  - tf: default
  - synthesis: default   # heuristic, recast, layers, references, ... (conf/synthesis/default.yaml)
  - _self_

render:
  shading: true       # the main job shows surfaces lit (the benchmark compares unshaded renders)

checkpoint: null      # a trained residual network (lfnet-train checkpoint); null = warping only
exact: false          # also ray-cast every view: ground truth, metrics.json and the speed-up
gif: true
quilt_aspect: null    # null = width / height of a view
display: null         # a Looking Glass device (lkg_go, lkg_portrait, lkg_16_landscape, lkg_16_portrait,
                      # lkg_32_landscape, lkg_32_portrait, lkg_65, lkg_legacy): its sweep and quilt
display_view_cone: null   # degrees of the device's view cone; null = the device's (about 40)
device: cpu
out: null             # output folder; null = the Hydra run folder

hydra:
  run:
    dir: outputs/synth/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
