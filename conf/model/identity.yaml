# warping alone (a zero residual): the baseline every network must beat; nothing is learned
_target_: lfnet.learn.module.LightFieldModule
net:
  _target_: lfnet.learn.models.Identity
  grid: [8, 8]
val_splits: ${data.val_splits}
loss_on_reference: true
channels_last: true           # convolutions in NHWC: 2-4x faster on the CPU, same results
zero_init_residual: false     # (no layers)
