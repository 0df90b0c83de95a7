# Built-in head phantom; set path=FILE to read a real volume instead
phantom:
  _target_: data_gen.phantoms.head   # built through Hydra: lfnet itself never imports data_gen
seed: 0
shape: [128, 128, 128]
path: null
percentiles: [0.5, 99.5]
