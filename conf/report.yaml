# lfnet-report: report.md + self-contained report.html + figures/*.png from an lfnet-eval folder
#   lfnet-report eval.dir=outputs/eval/2024-01-01/12-00-00 bench=outputs/bench/.../bench.json
eval:
  dir: null                   # a folder written by lfnet-eval (required)
sweep:
  dir: null                   # the sweep's folder; null: {eval.dir}/sweep when it holds sweep.json
bench: null                   # a bench.json (or its folder) from lfnet-bench to include
examples:
  methods: null               # methods shown in the example figures; null: the ranking method + the first warp
  gain: 4.0                   # amplification of difference and residual images
title: lfnet evaluation report
out: null                     # output folder; null = the Hydra run folder

hydra:
  run:
    dir: ${lfnet_or:${out},outputs/report/${now:%Y-%m-%d}/${now:%H-%M-%S}}
  job:
    name: report
    chdir: false
