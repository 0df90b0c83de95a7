# the EDSR body on the views stacked as channels (V*3 in and out)
_target_: lfnet.learn.module.LightFieldModule
net:
  _target_: lfnet.learn.models.StackedEDSR
  grid: [8, 8]
  n_resblocks: 4
  n_feats: 64
  act: elu
  in_extra: 0
val_splits: ${data.val_splits}
loss_on_reference: true
channels_last: true           # convolutions in NHWC: 2-4x faster on the CPU, same results
zero_init_residual: true      # start from the warp: zero output layer (false: PyTorch's default init, as the paper)
