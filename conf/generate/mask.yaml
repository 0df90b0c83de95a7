# @package _global_
# the learned reliability mask's study (docs/results/mask.md): the `small` camera (8x8 views of 64²) on the base
# phantom sizes (head 96³, heart 72x96x96) with fewer light fields, ~20 min per family on one core
#   lfnet-generate preset=mask out=data/mask
preset: mask
shard_size: 8
camera: {width: 64, height: 64}
heart:
  samples: {train: 32, unseen_volume: 12, unseen_tf: 12}
head:
  samples: {train: 48, unseen_volume: 16, unseen_tf: 16}
