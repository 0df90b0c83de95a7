# @package _global_
# a CPU run well under an hour on 2 cores that is still worth training on (docs/benchmarks.md)
preset: small
shard_size: 16
camera: {width: 64, height: 64}
heart:
  shape: [96, 128, 128]
  samples: {train: 300, unseen_volume: 50, unseen_tf: 50}
head:
  shape: [128, 128, 128]
  samples: {train: 300, unseen_volume: 50, unseen_tf: 50}
