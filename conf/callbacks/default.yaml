# the best checkpoint per validation split (val/{split}/psnr, mode max) and last.ckpt, in ${out}/checkpoints
best_per_split:
  _target_: lfnet.learn.train.best_checkpoints
  splits: ${data.val_splits}
  dirpath: ${out}/checkpoints
  metric: psnr
  save_top_k: 1
last:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${out}/checkpoints
  save_last: true
  save_top_k: 0
  every_n_epochs: 1
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
