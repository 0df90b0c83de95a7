#!/usr/bin/env bash
# The whole chain on the `small` presets, on the CPU: generate -> train AngularEDSR, Srinivasan3D and ours
# per family -> evaluate every method per split -> report. Resumable: generation skips complete shards and a
# finished training run (its train_summary.json) is not repeated.
#   scripts/run_small_study.sh [RUNS_DIR]          (default: runs/small)
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-runs/small}
BIN=.venv/bin
mkdir -p "$RUNS"
$BIN/lfnet-generate preset=small out=data/small progress=false
for fam in head heart; do
  for net in angular_edsr srinivasan3d ours; do
    exp=head_$net; [ "$net" = angular_edsr ] && exp=${fam}_$net
    dir=$RUNS/train/${fam}_$net
    if [ -f "$dir/train_summary.json" ]; then echo "done: $dir"; continue; fi
    $BIN/lfnet-train experiment=$exp data.root=data/small/$fam out=$dir
  done
  # evaluate the final weights (last.ckpt): the best-per-split checkpoints were chosen on these very splits;
  # copied to a name that becomes the method's name in the tables (ckpt:<file stem>)
  mkdir -p "$RUNS/models"
  for net in angular_edsr srinivasan3d ours; do
    cp "$RUNS/train/${fam}_$net/checkpoints/last.ckpt" "$RUNS/models/$net.ckpt"
  done
  M=$RUNS/models
  $BIN/lfnet-eval data.root=data/small/$fam out=$RUNS/eval/$fam sweep=$([ $fam = head ] && echo true || echo false) \
    "methods=[warp:two_layer,warp:threshold,warp:first_hit,warp:peak,warp:gradient,warp:expected,warp:two_layer+refine2,ckpt:$M/angular_edsr.ckpt,ckpt:$M/srinivasan3d.ckpt,ckpt:$M/ours.ckpt]"
  $BIN/lfnet-report eval.dir=$RUNS/eval/$fam bench=runs/bench_cpu3/bench.json out=$RUNS/report/$fam \
    "title=lfnet on the small $fam data set"
done
