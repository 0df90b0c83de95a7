# @package _global_
# overfit one light field (the same centre crop, no gamma) with Adam. With model=stacked_edsr the loss falls
# by ~100x in 150 steps on the tiny data set (tests/test_training.py); the paper's 4x8 AngularEDSR only
# learns the warp error away (~5x: its 3x3 filters on the remapped image see ~3 pixels of each view)
defaults:
  - override /trainer: cpu
  - override /callbacks: none
  - override /optim: adam
trainer:
  max_epochs: 150
  overfit_batches: 1
  limit_val_batches: 0
  num_sanity_val_steps: 0
  log_every_n_steps: 1
  enable_progress_bar: false
  gradient_clip_val: null
data:
  batch_size: 1
  crop: center
  patches_per_lf: 1
  gamma: null
  shuffle: false
  num_workers: 0
model:
  optimizer:
    lr: 3.0e-4
  scheduler: null
