# needs the tensorboard package (pip install tensorboard); `tensorboard --logdir OUT/tensorboard`
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${out}
  name: tensorboard
  default_hp_metric: false
