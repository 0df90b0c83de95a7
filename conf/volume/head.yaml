# Built-in head phantom; set path=FILE to read a real volume instead
phantom:
  _target_: data_gen.phantoms.head   # built through Hydra: lfnet itself never imports data_gen
seed: 0
shape: [128, 128, 128]
path: null           # a volume file or a DICOM folder (docs/real_data.md)
series: null         # the DICOM SeriesInstanceUID to read when the folder holds several
intensity: auto      # auto (CT in HU through a fixed window, else robust percentiles) | ct | percentile
percentiles: [0.5, 99.5]
compact: auto        # a file held as 16-bit levels, marched as they are: auto (over 161³ = 4.2 M voxels) | true | false
downsample: 1        # f: store the mean of each f×f×f block (f³ times less memory; for a volume that does not fit)
level: auto          # an OME-Zarr pyramid's level: auto (what the views need, within their frusta) | N (0 = finest)
memory_budget: null  # bytes or 2GB: a pyramid's held level and decoded chunks (null: 1/4 of the free memory, <= 2 GB)
