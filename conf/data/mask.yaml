# lfnet.learn.mask_module.MaskDataModule: the learned reliability mask's items (features + true warp error)
_target_: lfnet.learn.mask_module.MaskDataModule
root: null                    # a data set folder written by lfnet-generate (one family, e.g. data/small/head)
heuristic: two_layer          # the Z-buffer that drives the warp (first_hit is read too: the ray's front)
batch_size: 4                 # light fields per training batch
val_batch_size: 1             # light fields per validation batch (all views)
views_per_lf: 8               # random non-reference views per training light field
patch_size: null              # crop of each training view after the features; null: full views
disp_scale: ${model.net.disp_scale}
val_splits: [unseen_volume, unseen_tf]
train_split: train
num_workers: 0
pin_memory: auto
persistent_workers: true
multiprocessing_context: null
verify: lazy
shuffle: true
