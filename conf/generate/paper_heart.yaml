# @package _global_
# the paper's heart data set ("specific volume and TF"): 512² views, 8×8, 2000 + 200 + 200; for a GPU
preset: paper_heart
families: [heart]
shard_size: 8
camera: {width: 512, height: 512}
render: {device: cuda}
heart:
  shape: [192, 256, 256]
  samples: {train: 2000, unseen_volume: 200, unseen_tf: 200}
