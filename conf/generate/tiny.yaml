# @package _global_
# seconds on a laptop; for tests and smoke runs
preset: tiny
shard_size: 2
camera: {width: 16, height: 16}
heart:
  shape: [24, 32, 32]
  samples: {train: 4, unseen_volume: 2, unseen_tf: 2}
head:
  shape: [32, 32, 32]
  samples: {train: 4, unseen_volume: 2, unseen_tf: 2}
  subjects: {train: 3, unseen_volume: 2}
  tfs:
    train: {presets: [head_skin, head_brain], random: 2}
    unseen_tf: {presets: [head_mixed], random: 1}
