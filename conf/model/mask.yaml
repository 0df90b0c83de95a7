# the learned reliability mask (lfnet.learn.mask): a few 3x3 convolutions per view that predict the warp's
# squared colour error; use with data=mask (conf/experiment/mask_head.yaml)
_target_: lfnet.learn.mask_module.MaskModule
net:
  _target_: lfnet.learn.mask.MaskNet
  grid: [8, 8]
  n_feats: 16
  n_layers: 4
  error_threshold: 0.0075     # predicted squared error at score 1 (recast=auto); RMS 0.05 per channel
  disp_scale: 4.0             # disparities are ~0.3 px per grid step at 64²
val_splits: ${data.val_splits}
loss: poisson                 # poisson (ranks by the expected error) | log_mse
error_scale: 1.0e-3
select_budget: 0.05           # validation compares the masks at this re-cast share; checkpoints keep the best
