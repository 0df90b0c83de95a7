# Built-in heart phantom; set path=FILE to read a real volume instead
phantom:
  _target_: data_gen.phantoms.heart  # built through Hydra: lfnet itself never imports data_gen
seed: 0
shape: [96, 128, 128]
path: null
percentiles: [0.5, 99.5]
