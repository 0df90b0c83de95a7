# our variant: AngularEDSR with the warp's geometry as extra inputs, zero residual on the reference view
_target_: lfnet.learn.module.LightFieldModule
net:
  _target_: lfnet.learn.models.GeometryAwareEDSR
  grid: [8, 8]
  n_resblocks: 4
  n_feats: 8
  act: elu
  disp_scale: 2.0
  shift_scale: 8.0
  zero_reference: true
val_splits: ${data.val_splits}
loss_on_reference: true
channels_last: true           # convolutions in NHWC: 2-4x faster on the CPU, same results
zero_init_residual: true      # start from the warp: zero output layer (false: PyTorch's default init, as the paper)
