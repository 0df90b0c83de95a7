# lfnet-generate: synthetic light-field data sets with generalisation splits (docs/datasets.md).
#   lfnet-generate preset=small out=data/small
# A preset (conf/generate/*.yaml) holds only its deltas to this file.
defaults:
  - render: default           # ray-marching settings shared with lfnet-synth (conf/render/)
  - _self_
  - preset: tiny

preset: tiny                  # informational; set by each preset file
out: null                     # output folder (default: the Hydra run folder); one sub-folder per family
seed: 0                       # sample i of split s depends only on (seed, family, s, i)
families: [heart, head]       # which families to generate; each becomes out/{family}/
shard_size: 16                # samples per HDF5 shard (the unit of resuming and of distribution)

# distribution (do not change the content): process shard_index of num_shards writes every
# num_shards-th shard; a final `merge=true` validates the union and writes manifest.json
shard_index: 0
num_shards: 1
merge: false

# reading: summary + preview PNG of the data set at data.root (or of out= when data.root is null)
info: false
data:
  root: null
preview:
  samples: 4                  # reference views per split in the preview

progress: true                # tqdm progress bar with ETA
volume_cache: 32              # subjects kept in memory while generating
pause_after_shard_s: 0.0      # sleep after each shard (tests use it to interrupt a run)

camera:                       # 8×8 low-baseline light field placed as in the paper
  rows: 8
  cols: 8
  width: 64
  height: 64
  baseline: 0.006             # world units (the volume's longest side is 1)
  fov_deg: 30.0               # vertical
  convergence: null           # null: parallel views; a depth: sheared views converging there
  r_min: 1.8                  # the reference eye lies uniformly in the shell r_min ≤ |eye| ≤ r_max
  r_max: 2.6
  target_jitter: 0.05         # looks at the centre ± this offset
  up_jitter_deg: 180.0        # random up vector (rotation about the view axis)
  clip_probability: 0.3       # chance of a clipping plane whose normal is the view direction
  clip_range: [0.2, 0.6]      # share of the box's half-diagonal cut away in front of its centre

render:                       # conf/render/default.yaml (step, early_termination, …) plus:
  heuristics: [first_hit, threshold, two_layer, peak, gradient, expected]   # Z-buffers stored per sample
  backend: auto               # numba on the CPU, torch on CUDA
  device: cpu                 # cpu | cuda
  settings: {}                # further lfnet.render.RenderSettings fields, e.g. {first_hit_eps: 0.02}

volumes:                      # subjects from files instead of phantoms (docs/datasets.md)
  dir: null                   # a folder of volume files: then they are the subjects, split by file
  shape: null                 # resample every file to (D, H, W); null: native size
  pattern: "*"                # glob inside volumes.dir
  unseen_fraction: 0.2        # share of the files held out for unseen_volume
  percentiles: [0.5, 99.5]    # intensity normalisation of files

writer:
  compression: gzip           # gzip | null
  level: 4

heart:                        # the paper's "specific volume and TF" case
  phantom:
    _target_: data_gen.phantoms.heart
    _partial_: true
  shape: [72, 96, 96]         # phantom size (D, H, W); the heart's box is 0.748 : 1 : 1
  samples: {train: 300, unseen_volume: 50, unseen_tf: 50}
  subjects:                   # phantom seeds: a count (consecutive seeds) or a list
    train: [0, 1]
    unseen_volume: [2]
  tfs:                        # presets by name, random TFs by seed list or count
    train: {presets: [heart_vessels, heart_chambers], random: [0, 1]}
    unseen_tf: {presets: [], random: [100, 101, 102]}

head:                         # the paper's widely varying case
  phantom:
    _target_: data_gen.phantoms.head
    _partial_: true
  shape: [96, 96, 96]
  samples: {train: 300, unseen_volume: 50, unseen_tf: 50}
  subjects:
    train: 24
    unseen_volume: 6
  tfs:
    train: {presets: [head_skin, head_bone, head_brain], random: 24}
    unseen_tf: {presets: [head_mixed], random: 8}

hydra:
  run:
    dir: ${lfnet_or:${out},outputs/generate/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  job:
    name: generate            # the log file's name (Hydra would name it after lfnet/config/hydra.py)
    chdir: false
