#!/usr/bin/env bash
# The learned reliability mask's study (docs/results/mask.md), on the CPU: generate the `small` data sets (skipped
# when complete) -> train the mask per family (lfnet-train experiment=mask_{head,heart}) -> compare it with the
# analytic mask and the oracle at 1 / 2 / 5 % re-cast budgets on both unseen splits (scripts/mask_study.py:
# mask_study.json + mask_study.md). With SEEDS="0 1 2" it also trains the headline residual network (ours, Adam)
# on the head family once per seed for EPOCHS epochs and evaluates the seeds against the warp; lfnet-report then
# shows their mean ± spread in its verdict table. A finished training run (its train_summary.json) is not repeated.
# Every job runs on one thread (the build machine's cores are shared).
#   [SEEDS="0 1 2"] [EPOCHS=3] scripts/run_mask_study.sh [RUNS_DIR] [DATA_DIR]     (defaults: runs/mask, data/small)
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-runs/mask}
DATA=${2:-data/small}
BIN=${BIN:-.venv/bin}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1
mkdir -p "$RUNS"
$BIN/lfnet-generate preset=small out="$DATA" progress=false
for fam in head heart; do
  dir=$RUNS/$fam
  if [ -f "$dir/train_summary.json" ]; then echo "done: $dir"; continue; fi
  $BIN/lfnet-train experiment=mask_$fam data.root="$DATA/$fam" out="$dir" trainer.enable_progress_bar=false
done
$BIN/python scripts/mask_study.py --data "$DATA" --runs "$RUNS" --out "$RUNS/study"

# the 3-seed part: ours (Adam, the training default) on head, EPOCHS epochs per seed
SEEDS=${SEEDS:-}
[ -z "$SEEDS" ] && exit 0
EPOCHS=${EPOCHS:-3}
M=$RUNS/seeds/models
mkdir -p "$M"
specs="warp:two_layer"
for s in $SEEDS; do
  dir=$RUNS/seeds/head_ours_s$s
  [ -f "$dir/train_summary.json" ] || $BIN/lfnet-train experiment=head_ours seed=$s data.root="$DATA/head" out="$dir" \
    trainer.max_epochs="$EPOCHS" trainer.enable_progress_bar=false
  cp "$dir/checkpoints/last.ckpt" "$M/ours_s$s.ckpt"
  specs="$specs,ckpt:$M/ours_s$s.ckpt"
done
$BIN/lfnet-eval data.root="$DATA/head" out="$RUNS/seeds/eval" splits=[unseen_volume,unseen_tf] timing.enabled=false \
  lpips=false "methods=[$specs]"
# the speed/accuracy sweep (layers, baselines) with seed 0's network as the trained 4x8 point
first=$(echo $SEEDS | cut -d' ' -f1)
$BIN/python scripts/sweep.py out="$RUNS/seeds/sweep_run" "+speed_accuracy.checkpoints={4x8:$M/ours_s$first.ckpt}"
$BIN/lfnet-report eval.dir="$RUNS/seeds/eval" sweep.dir="$RUNS/seeds/sweep_run/sweep" out="$RUNS/seeds/report" "title=ours with Adam over three seeds on the small head data set"
mkdir -p docs/results/seeds
cp "$RUNS/seeds/report/report.md" docs/results/seeds/
rm -rf docs/results/seeds/figures && cp -r "$RUNS/seeds/report/figures" docs/results/seeds/
