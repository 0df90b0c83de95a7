# @package _global_
# a short real run on the CPU: 2 epochs of 4 batches, 2 validation light fields per split, checkpoints written
defaults:
  - override /trainer: cpu
trainer:
  max_epochs: 2
  limit_train_batches: 4
  limit_val_batches: 2
  log_every_n_steps: 1
  enable_progress_bar: false
data:
  num_workers: 0
  pin_memory: false
