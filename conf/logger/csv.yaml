# metrics.csv under ${out}/csv/version_N (a resumed run adds a version)
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${out}
  name: csv
