# one GPU; add trainer.precision=16-mixed (or bf16-mixed) for mixed precision, data.num_workers=8 for warping
defaults:
  - default
accelerator: gpu
devices: 1
