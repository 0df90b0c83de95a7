# @package _global_
# the paper's head data set (many subjects × many TFs): 256² views, 8×8, 2000 + 400 + 400; for a GPU
preset: paper_head
families: [head]
shard_size: 16
camera: {width: 256, height: 256}
render: {device: cuda}
head:
  shape: [256, 256, 256]
  samples: {train: 2000, unseen_volume: 400, unseen_tf: 400}
  subjects: {train: 40, unseen_volume: 10}
  tfs:
    train: {presets: [head_skin, head_bone, head_brain], random: 64}
    unseen_tf: {presets: [head_mixed], random: 16}
