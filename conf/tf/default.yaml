# Transfer function (lfnet.transfer.TransferFunction; built by lfnet.config.scene.build_tf)
preset: null        # null = the volume's default preset; names: lfnet.transfer.TransferFunction.presets()
random_seed: null   # an integer: a random TF instead
path: null          # a ParaView colour-map JSON preset or an Inviwo .itf (data values mapped like the volume's)
