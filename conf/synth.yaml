# lfnet-synth: synthesise one light field from one ray-cast view (the project's main job)
defaults:
  - volume: head
  - camera: default
  - render: default
  - tf: default
  - reliability: default
  - layering: default
  - _self_

render:
  shading: true       # the main job shows surfaces lit (the benchmark compares unshaded renders)

heuristic: two_layer  # first_hit | threshold | two_layer | peak | gradient | expected
refine_steps: 0       # fixed-point refinement of the warp (0 = the paper's single read)
recast: 0             # ray-cast exactly where the warp is unreliable: 0 (off) | a fraction of the pixels | auto
layers: 1             # depth layers per reference ray, 1-8 (1 = single-depth synthesis; layering/ tunes them)
depth_path: auto      # zbuffer | linear | auto (Z-buffer unless too imprecise)
checkpoint: null      # a trained residual network (lfnet-train checkpoint); null = warping only
mask: analytic        # what ranks the pixels to re-cast: analytic (the reliability score) | learned
mask_checkpoint: null # the learned mask (lfnet-train experiment=mask_head checkpoint), with mask=learned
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
