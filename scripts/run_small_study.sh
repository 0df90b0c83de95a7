#!/usr/bin/env bash
# The whole chain on the `small` presets, on the CPU: generate -> train AngularEDSR, Srinivasan3D and ours
# per family with the paper's SGD (optim=sgd; Adam is the default since the ablation below) -> evaluate every
# method per split -> residual diagnostics -> report, whose report.md and figures are copied to
# docs/results/{family}/ (report.html stays in RUNS). Resumable: generation skips complete shards and a finished
# training run (its train_summary.json) is not repeated.
#   [BENCH=bench.json] scripts/run_small_study.sh [RUNS_DIR]          (default: runs/small)
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-runs/small}
BIN=.venv/bin
BENCH=${BENCH:-runs/bench_cpu3/bench.json}   # an lfnet-bench output for the report's timing section
mkdir -p "$RUNS"
$BIN/lfnet-generate preset=small out=data/small progress=false
for fam in head heart; do
  for net in angular_edsr srinivasan3d ours; do
    exp=head_$net; [ "$net" = angular_edsr ] && exp=${fam}_$net
    dir=$RUNS/train/${fam}_$net
    if [ -f "$dir/train_summary.json" ]; then echo "done: $dir"; continue; fi
    $BIN/lfnet-train experiment=$exp optim=sgd data.root=data/small/$fam out=$dir   # the paper's recipe
  done
  # evaluate the final weights (last.ckpt): the best-per-split checkpoints were chosen on these very splits;
  # copied to a name that becomes the method's name in the tables (ckpt:<file stem>)
  M=$RUNS/models_$fam
  mkdir -p "$M"
  for net in angular_edsr srinivasan3d ours; do
    cp "$RUNS/train/${fam}_$net/checkpoints/last.ckpt" "$M/$net.ckpt"
  done
  $BIN/lfnet-eval data.root=data/small/$fam out=$RUNS/eval/$fam sweep=$([ $fam = head ] && echo true || echo false) \
    "methods=[warp:two_layer,warp:threshold,warp:first_hit,warp:peak,warp:gradient,warp:expected,warp:two_layer+refine2,ckpt:$M/angular_edsr.ckpt,ckpt:$M/srinivasan3d.ckpt,ckpt:$M/ours.ckpt]"
  $BIN/python scripts/residual_diagnostics.py data/small/$fam $M/{angular_edsr,srinivasan3d,ours}.ckpt \
    --out "$RUNS/eval/$fam/residuals.json" > "$RUNS/eval/$fam/residuals.md"
  $BIN/lfnet-report eval.dir=$RUNS/eval/$fam bench=$BENCH out=$RUNS/report/$fam "title=lfnet on the small $fam data set"
  mkdir -p docs/results/$fam
  cp "$RUNS/report/$fam/report.md" docs/results/$fam/
  rm -rf docs/results/$fam/figures && cp -r "$RUNS/report/$fam/figures" docs/results/$fam/
done
# Ablation: the optimiser. The SGD runs above (the paper's recipe) leave the residual collapsed; the same networks
# trained with Adam (optim=adam, lr 1e-3) under the same epoch and time limits, against warping and the SGD runs.
# (ours on both families; the paper's AngularEDSR on head, to tell the optimiser's share from the network's.)
for fam in head heart; do
  nets="ours"; [ $fam = head ] && nets="ours angular_edsr"
  M=$RUNS/models_$fam
  specs="warp:two_layer"
  for net in $nets; do
    exp=head_$net; [ "$net" = angular_edsr ] && exp=${fam}_$net
    dir=$RUNS/train/${fam}_${net}_adam
    [ -f "$dir/train_summary.json" ] || $BIN/lfnet-train experiment=$exp optim=adam data.root=data/small/$fam out=$dir
    cp "$dir/checkpoints/last.ckpt" "$M/${net}_adam.ckpt"
    specs="$specs,ckpt:$M/$net.ckpt,ckpt:$M/${net}_adam.ckpt"
  done
  $BIN/lfnet-eval data.root=data/small/$fam out=$RUNS/eval/${fam}_adam sweep=false timing.repeats=1 "methods=[$specs]"
  ckpts=$(echo "$specs" | tr ',' '\n' | sed -n 's/^ckpt://p')
  $BIN/python scripts/residual_diagnostics.py data/small/$fam $ckpts \
    --out "$RUNS/eval/${fam}_adam/residuals.json" > "$RUNS/eval/${fam}_adam/residuals.md"
  $BIN/lfnet-report eval.dir=$RUNS/eval/${fam}_adam out=$RUNS/report/${fam}_adam "title=SGD vs Adam on the small $fam data set"
done
