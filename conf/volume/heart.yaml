# Built-in heart phantom; set path=FILE to read a real volume instead
phantom:
  _target_: data_gen.phantoms.heart  # built through Hydra: lfnet itself never imports data_gen
seed: 0
shape: [96, 128, 128]
path: null           # a volume file or a DICOM folder (docs/real_data.md)
series: null         # the DICOM SeriesInstanceUID to read when the folder holds several
intensity: auto      # auto (CT in HU through a fixed window, else robust percentiles) | ct | percentile
percentiles: [0.5, 99.5]
