# a plain 3-D CNN on RGB (BatchNorm3d + ELU)
_target_: lfnet.learn.module.LightFieldModule
net:
  _target_: lfnet.learn.models.C3D
  grid: [8, 8]
  n_layers: 4
  n_feats: 32
  act: elu
val_splits: ${data.val_splits}
loss_on_reference: true
channels_last: true           # convolutions in NHWC: 2-4x faster on the CPU, same results
zero_init_residual: true      # start from the warp: zero output layer (false: PyTorch's default init, as the paper)
