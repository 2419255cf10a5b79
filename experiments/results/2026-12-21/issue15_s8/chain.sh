#!/bin/bash
# issue 15 item 2 s8: train (checks / no checks, the shipped recipe trunk [128,32] seed 1), evaluate
cd /work/main
P=".venv/bin/python experiments/s8_pce_checks.py"
log() { echo "== $1 $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"; }
log train_checks; nice -n 10 $P train --out out/s8_pce/model_checks --seed 1
log train_scene2; nice -n 10 $P train --out out/s8_pce/model_scene2 --seed 1 --no-checks
log eval_unseen3; nice -n 10 $P eval out/s8_pce/labels_unseen3 --models out/s8_pce/model_checks out/s8_pce/model_scene2 > out/s8_pce/eval_unseen3.json
log eval_unseen2; nice -n 10 $P eval out/e15/labels_unseen2 --models out/s8_pce/model_checks out/s8_pce/model_scene2 > out/s8_pce/eval_unseen2.json
log eval_pce_shipped_unseen3; nice -n 10 .venv/bin/mjx-reorient eval-pce models/default out/s8_pce/labels_unseen3 --train-labels $(ls -d out/e15/train_b* | paste -sd,) --repeats 20
log done
