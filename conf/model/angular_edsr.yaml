# the paper's network (§3.4): EDSR without upsampling, tanh output, on the angular-remapped light field;
# the authors' size 4 blocks x 8 features, ELU (5 699 parameters)
_target_: lfnet.learn.module.LightFieldModule
net:
  _target_: lfnet.learn.models.AngularEDSR
  grid: [8, 8]                # must equal the data set's grid (checked before training)
  n_resblocks: 4
  n_feats: 8
  act: elu
  res_scale: 1.0
  mean_shift: false
  in_extra: 0                 # 1: the disparity map as an extra input channel
val_splits: ${data.val_splits}
loss_on_reference: true       # the paper's loss covers every view; metrics always exclude the reference
channels_last: true           # convolutions in NHWC: 2-4x faster on the CPU, same results
zero_init_residual: true      # start from the warp: zero output layer (false: PyTorch's default init, as the paper)
