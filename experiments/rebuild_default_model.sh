#!/usr/bin/env bash
# Rebuild the default model (models/default: the scene PCE, priced from the first plan on; MODEL=dir for another) from nothing with fixed seeds (issue 15): solver-domain labels, stages
# I-III, export, copy. Labels are resumable: run it again after an interruption to continue.
#
#   experiments/rebuild_default_model.sh                 # everything (hours on a 2-core CPU)
#   STAGES=1 experiments/rebuild_default_model.sh        # the shipped PCE (since 2026-12-21
#                                  # session 7): a shared [128, 32] trunk on all 10 batches, seed 1
#   BATCHES="0 1 2 5 7" STAGES=1 MODEL=models/scene_pce TRAIN_ARGS= experiments/rebuild_default_model.sh
#                                  # the previous default: two [256, 128] heads on 5 batches
#
# Training labels: batch b = 30 scenes (sample_problem seeds 1000+30b .. 1029+30b) of training
# objects, 4,096 segments, dataset seed 150+10b. Held-out labels (the gate and the reported
# figures): 60 scenes (seeds 9000..9059) of the held-out objects, 3,000 segments, seed 151.
set -euo pipefail
cd "$(dirname "$0")/.."
MJX=.venv/bin/mjx-reorient
OUT=${OUT:-out/e15}
BATCHES=${BATCHES:-"0 1 2 3 4 5 6 7 8 9"}
STAGES=${STAGES:-"1 2 3"}
RUN=${RUN:-default-rebuild}
MODEL=${MODEL:-models/default}
SEED=${SEED:-1}
BASE=${BASE:-$MODEL}  # the model whose RPP (and README) the new PCE is merged with
TRAIN_ARGS=${TRAIN_ARGS-"--scene-pce.hidden 128 32 --scene-pce.trunk"}  # more train options ("" for the [256, 128] heads)
mkdir -p "$OUT"
$MJX labels --n 0 --n-test 3000 --seed 151 --scenes 9000..9059 --objects test --backend cpu \
  --chunk-size 1024 --out "$OUT/labels_unseen" --no-progress
dirs=()
for b in $BATCHES; do
  lo=$((1000 + 30 * b)); hi=$((lo + 29))
  $MJX labels --n 4096 --n-test 0 --seed $((150 + 10 * b)) --scenes $lo..$hi --objects train \
    --backend cpu --chunk-size 1024 --out "$OUT/train_b$b" --no-progress
  dirs+=("$OUT/train_b$b")
done
labels=$(IFS=,; echo "${dirs[*]}")
# shellcheck disable=SC2086
$MJX train --preset small --labels-dir "$labels" --unseen-dir "$OUT/labels_unseen" \
  --name "$RUN" --seed "$SEED" --stages $STAGES $TRAIN_ARGS
# The PCE into $MODEL (its README kept; an RPP of this run, if any, comes with it).
if [ -d "runs/$RUN/model" ]; then
  .venv/bin/python -c "from mjx_reorient.learn.export import merge_pce; merge_pce('runs/$RUN', '$BASE', '$MODEL')"
else
  echo "rebuild_default_model: runs/$RUN has no exported model (its PCE was rejected by the gate)" >&2
  exit 1
fi
$MJX eval-pce "$MODEL" "$OUT/labels_unseen"
