# Srinivasan et al.'s 3-D occlusion network: 3x3x3 convs over (views, y, x), RGB + disparity in
_target_: lfnet.learn.module.LightFieldModule
net:
  _target_: lfnet.learn.models.Srinivasan3D
  grid: [8, 8]
  n_layers: 5
  n_feats: 8
  act: leaky_relu
  disp_scale: 1.0
val_splits: ${data.val_splits}
loss_on_reference: true
channels_last: true           # convolutions in NHWC: 2-4x faster on the CPU, same results
zero_init_residual: true      # start from the warp: zero output layer (false: PyTorch's default init, as the paper)
