# Built-in heart phantom (data_gen.phantoms.heart)
phantom: heart
seed: 0
shape: [96, 128, 128]
path: null
percentiles: [0.5, 99.5]
