#!/usr/bin/env bash
# Issue 18 item 1, diagnosis (session 8): the solver-domain dataset at 2,000 + 500 labels with the
# GPU kernel (cold, then warm compile cache) and with MuJoCo C on the same host's CPU, each with a
# Python stack dumped every 60 s (and on a crash) into $OUT/stacks_TAG.txt, so that a run that does
# not end in its time limit still says where its time went. Usage (device machine, repository root,
# carried wheels installed): OUT=dir bash experiments/gpu_labels_probe.sh
set -u
ulimit -s unlimited
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false MJX_REORIENT_JAX_CACHE=/tmp/mjc JAX_COMPILATION_CACHE_DIR=/tmp/mjc
(while true; do nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits >> "$OUT/gpu_mem.txt"; sleep 1; done) &
for spec in cold:gpu:235 warm:gpu:180 cpu:cpu:150; do
  IFS=: read tag be lim <<< "$spec"
  s=$(date +%s)
  TAG=$tag timeout $lim python3 experiments/gpu_labels_probe.py labels --n 2000 --n-test 500 --backend $be --chunk-size 2500 --out /tmp/lp_$tag > "$OUT/$tag.log" 2>&1
  echo "$tag rc=$? $(( $(date +%s) - s )) s" | tee -a "$OUT/steps.txt"
  cp /tmp/lp_$tag/metadata.json "$OUT/metadata_$tag.json" 2>/dev/null
  tail -c 400 "$OUT/$tag.log"
done
echo "peak_gpu_mib $(sort -n "$OUT/gpu_mem.txt" | tail -1)" | tee -a "$OUT/steps.txt"
