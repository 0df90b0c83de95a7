# @package _global_
# one Lightning fast_dev_run on the CPU: a training and a validation batch per split; no logs and no best
# checkpoints (Lightning still leaves a last.ckpt), so it checks the whole config in seconds
defaults:
  - override /trainer: cpu
trainer:
  fast_dev_run: true
  enable_progress_bar: false
data:
  num_workers: 0
  pin_memory: false
