# Built-in head phantom (data_gen.phantoms.head); set path=FILE to read a real volume instead
phantom: head
seed: 0
shape: [128, 128, 128]
path: null
percentiles: [0.5, 99.5]
