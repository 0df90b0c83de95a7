# @package model
# optim=sgd: the paper's optimisation (§4.3): SGD, Nesterov momentum 0.9, lr 0.1, L2 1e-4, cosine annealing with warm
# restarts; gradients are clipped at norm 0.4 by the trainer (trainer.gradient_clip_val)
optimizer:
  _target_: torch.optim.SGD
  _partial_: true
  lr: 0.1
  momentum: 0.9
  nesterov: true
  weight_decay: 1.0e-4
scheduler:
  _target_: torch.optim.lr_scheduler.CosineAnnealingWarmRestarts
  _partial_: true
  T_0: 10                     # first period, in scheduler_interval units
  T_mult: 2
  eta_min: 1.0e-5
scheduler_interval: epoch     # epoch | step
