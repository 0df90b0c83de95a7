# lfnet.learn.datamodule.LightFieldDataModule: warps on the fly from the stored Z-buffer of `heuristic`
_target_: lfnet.learn.datamodule.LightFieldDataModule
root: null                    # a data set folder written by lfnet-generate (one family, e.g. data/small/head)
heuristic: two_layer          # first_hit | threshold | two_layer | peak | gradient | expected
batch_size: 2                 # light fields per training batch (each gives patches_per_lf patches)
val_batch_size: 1             # light fields per validation batch (full views)
patch_size: 128               # the paper: 128x128 patches; clamped to the view size
patches_per_lf: 4             # the paper: 4 random patches per light field per epoch
crop: random                  # random | center | none (full views)
gamma: [0.4, 1.0]             # random gamma U(low, high) on input and target; null: off
val_splits: [unseen_volume, unseen_tf]
train_split: train
num_workers: 0                # DataLoader workers (the warp runs there, one numba thread each)
pin_memory: auto              # true | false | auto (when CUDA is available)
persistent_workers: true      # only with num_workers > 0
multiprocessing_context: null # null (forkserver) | spawn | fork (unsafe once numba ran in the parent)
refine_steps: 0               # warp refinement (0: the paper's single read)
warp_threads: 1               # numba threads per warp (null: all); 1 keeps its OpenMP pool off torch's cores
verify: lazy                  # shard checksums: lazy (first read) | eager (at start)
shuffle: true
