# @package _global_
# The learned reliability mask on the head family (docs/results/mask.md):
#   lfnet-train experiment=mask_head data.root=data/small/head out=runs/mask/head
# About 1 s per step on one CPU core at 64² views (4 light fields x 8 views per step).
defaults:
  - override /data: mask
  - override /model: mask

data:
  root: data/small/head

trainer:
  max_epochs: 6
  max_time: "00:00:20:00"
  limit_val_batches: 25       # 25 whole light fields per validation split
  log_every_n_steps: 10
  gradient_clip_val: 1.0
