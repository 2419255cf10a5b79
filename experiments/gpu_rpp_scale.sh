#!/usr/bin/env bash
# Issue 15 item 3 in one device call: the fast RPP's pool (thousands of training problems) and
# ES's references of held-out problems on the host's many cores, the DQN on the GPU, eval-rpp.
# Usage (device machine, repository root, carried wheels installed): OUT=dir bash experiments/gpu_rpp_scale.sh
set -u
OUT=${OUT:-gpu_out}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false MJX_REORIENT_CACHE=/tmp/mjxr_cache
W=${W:-$(( $(nproc) - 1 ))}
t0=$(date +%s)
log() { echo "$* at $(( $(date +%s) - t0 )) s" | tee -a "$OUT/steps.txt"; }
nproc >> "$OUT/steps.txt"; lscpu | grep "Model name" >> "$OUT/steps.txt"
JAX_PLATFORMS=cpu python3 experiments/rpp_at_scale.py refs --seeds "${REFS:-7000000:7001200}" --workers "$W" \
  --cache /tmp/rpp_ref/test --time-limit "${REFS_S:-130}" >> "$OUT/steps.txt" 2>> "$OUT/err.txt"
log refs
JAX_PLATFORMS=cpu python3 experiments/rpp_at_scale.py pool --seeds "${POOL:-0:4000}" --workers "$W" \
  --out /tmp/rpp_pool --time-limit "${POOL_S:-270}" >> "$OUT/steps.txt" 2>> "$OUT/err.txt"
log pool
timeout "${TRAIN_S:-90}" python3 -m mjx_reorient.learn.rpp_feat_train --pool /tmp/rpp_pool \
  --pce models/paper_mlp --out /tmp/rpp_model --steps "${STEPS:-30000}" --save-tables "$OUT/tables.npz" > "$OUT/train.log" 2>&1
log "train rc=$?"
timeout 40 python3 -m mjx_reorient.cli.main eval-rpp --model /tmp/rpp_model --n 1200 \
  --ref-cache /tmp/rpp_ref/test --json "$OUT/eval_rpp.json" > "$OUT/eval_rpp.txt" 2>&1
log "eval rc=$?"
tar czf "$OUT/refs.tgz" -C /tmp rpp_ref
tar czf "$OUT/model.tgz" -C /tmp rpp_model
ls /tmp/rpp_pool | wc -l >> "$OUT/steps.txt"
tail -3 "$OUT/train.log"; cat "$OUT/eval_rpp.txt"; cat "$OUT/steps.txt"; tail -5 "$OUT/err.txt"
