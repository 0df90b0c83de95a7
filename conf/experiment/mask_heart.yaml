# @package _global_
# The learned reliability mask on the heart family (docs/results/mask.md):
#   lfnet-train experiment=mask_heart data.root=data/small/heart out=runs/mask/heart
# On one CPU core at 64² views: ~0.3 s per step (4 light fields x 8 views), 75 steps per epoch of the `small`
# data set, 8 epochs in ~8 min with validation.
defaults:
  - override /data: mask
  - override /model: mask

data:
  root: data/small/heart

model:
  optimizer:
    lr: 3.0e-3                # measured: 1e-3 learns the same ranking about twice as slowly
  scheduler:
    T_0: 8                    # one cosine decay over the run
    T_mult: 1

trainer:
  max_epochs: 8
  max_time: "00:00:20:00"
  limit_val_batches: 25       # 25 whole light fields per validation split
  log_every_n_steps: 10
  gradient_clip_val: 1.0
