# @package _global_
# The EDSR body on the views stacked as channels (every filter sees all views) on the head family.
# Sized for the `small` data set (lfnet-generate preset=small out=data/small: 300 training light fields of
# 8x8x64²) on a CPU: ~5.8 steps/s on 2 cores (docs/benchmarks.md); 21 epochs of 150 steps, each followed
# by 50 validation light fields, take ~15 min.
#   lfnet-train experiment=head_stacked_edsr
# For paper scale on a GPU see heart_angular_edsr.yaml.
defaults:
  - override /model: stacked_edsr

data:
  root: data/small/head
  heuristic: two_layer
  patch_size: 32              # 64² views: four 32² patches per light field per epoch
  patches_per_lf: 4
  batch_size: 2               # light fields per step (8 patches)

model:
  scheduler_interval: step
  scheduler:
    T_0: 450                  # a warm restart every 3 epochs (450 steps)
    T_mult: 1

trainer:
  max_epochs: 21
  max_time: "00:00:15:00"     # a hard stop after 15 minutes (last.ckpt is written at each epoch end)
  limit_val_batches: 25       # 25 full light fields per validation split
  log_every_n_steps: 10
