#!/bin/bash
cd /work/main
P=".venv/bin/python experiments/s8_pce_checks.py"
log() { echo "== $1 $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"; }
log features_v2; nice -n 10 $P features out/e15/labels_unseen2 out/s8_pce/labels_unseen3 $(ls -d out/e15/train_b*)
log train_checks2; nice -n 10 $P train --out out/s8_pce/model_checks2 --seed 1
log eval_unseen3; nice -n 10 $P eval out/s8_pce/labels_unseen3 --models out/s8_pce/model_checks2 > out/s8_pce/eval2_unseen3.json
log eval_unseen2; nice -n 10 $P eval out/e15/labels_unseen2 --models out/s8_pce/model_checks2 > out/s8_pce/eval2_unseen2.json
log done
