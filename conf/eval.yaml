# lfnet-eval: score synthesis methods per split of a data set (docs/evaluation.md)
#   lfnet-eval data.root=data/small/head methods=[warp:two_layer,ckpt:runs/x/last.ckpt] max_samples=50
#   lfnet-eval data.root=data/small/head sweep=true      # also the speed/accuracy sweep (into out/sweep)
#   lfnet-eval sweep=true speed_accuracy=fast            # only a small sweep (no data set)
defaults:
  - speed_accuracy: default   # the sweep's settings (conf/speed_accuracy/*.yaml)
  - _self_

sweep: false                  # true: also run the speed/accuracy sweep (lfnet.evaluation.sweep.run_sweep)

data:
  root: null                  # one data set's folder (holding manifest.json); null with sweep=true: only the sweep
splits: null                  # null: every split of the data set; or e.g. [unseen_volume, unseen_tf]
max_samples: null             # light fields per split (evenly spaced); null: all
methods:                      # strings (see below) or mappings {name, heuristic, refine_steps, checkpoint, model}
  - warp:two_layer            # warping alone with a depth heuristic's Z-buffer
  - warp:threshold
  - warp:first_hit
  - warp:peak
  - warp:gradient
  - warp:expected
  - warp:two_layer+refine2    # with two fixed-point refinement steps
  # - ckpt:PATH               # a trained network after the two_layer warp (ckpt:PATH+threshold, +refine2 ...)
  # - model:lfnet.learn.models.Identity   # a network class built untrained (Identity: the zero residual)
  # - warp:two_layer+recast0.05+learnedmask  # 5 % re-cast, ranked by the learned mask of mask_checkpoint
mask_checkpoint: null         # the learned reliability mask (lfnet-train experiment=mask_head) of +learnedmask methods
lpips: true                   # needs the cached AlexNet weights; otherwise reported unavailable with the reason
st_lpips: true                # ST-LPIPS (alex) from the checkpoint in the stlpips-pytorch wheel; views >= 21x21 px
examples:
  method: null                # ranks light fields for the low/middling/high examples; null: the first network
                              # method, else the first method
  views: [0, -1]              # views stored per example (0: upper left, -1: lower right)
timing:                       # the paper's Table 1 per method, next to ray-casting every view
  enabled: true
  split: null                 # whose samples are re-rendered; null: the first evaluated split
  samples: 1                  # light fields re-rendered (their scenes are rebuilt from the ids)
  repeats: 3                  # median of this many calls after a warm-up
  cnn_repeats: null           # null: repeats
  size: null                  # [H, W] to time at instead of the data set's image size
  scenes:                     # rebuilds a sample's scene from its ids (lfnet never imports data_gen itself)
    _target_: data_gen.scenes.dataset_scene
    _partial_: true
preview_samples: 4
device: cpu
out: null                     # output folder; null = the Hydra run folder

hydra:
  run:
    dir: ${lfnet_or:${out},outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  job:
    name: eval
    chdir: false
