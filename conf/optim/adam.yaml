# @package model
# the default (docs/training.md: it learns on a small budget where the paper's SGD does not); the same
# warm-restart schedule as sgd.yaml
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-3
  weight_decay: 0.0
scheduler:
  _target_: torch.optim.lr_scheduler.CosineAnnealingWarmRestarts
  _partial_: true
  T_0: 10
  T_mult: 2
  eta_min: 1.0e-6
scheduler_interval: epoch
