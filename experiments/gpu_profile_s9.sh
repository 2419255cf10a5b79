#!/usr/bin/env bash
# Issue 18 item 1, session 9: where the warm GPU labeller's time goes. Fills the JAX and stage
# caches with one cold run of the default dataset (2,000 + 500 labels, one chunk), then runs it
# warm under cProfile and prints the functions by cumulative and by own time. One 600 s device
# call, wheels installed, repository root:  OUT=dir bash experiments/gpu_profile_s9.sh
set -u
OUT=${OUT:-gpu_out}
mkdir -p "$OUT"
ulimit -s unlimited
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export MJX_REORIENT_JAX_CACHE=/tmp/mjc_p9 JAX_COMPILATION_CACHE_DIR=/tmp/mjc_p9
rm -rf /tmp/mjc_p9 /tmp/lp9_*
args="labels --n 2000 --n-test 500 --backend gpu --chunk-size 2500 --no-progress"
s=$(date +%s)
timeout "${COLD_S:-240}" python3 experiments/count_kernel_compiles.py $args --out /tmp/lp9_cold > "$OUT/cold.log" 2>&1
echo "cold rc=$? $(( $(date +%s) - s )) s" | tee "$OUT/steps.txt"
s=$(date +%s)
timeout "${WARM_S:-200}" python3 -m cProfile -o "$OUT/warm.prof" experiments/count_kernel_compiles.py $args --out /tmp/lp9_warm > "$OUT/warm.log" 2>&1
echo "warm rc=$? $(( $(date +%s) - s )) s" | tee -a "$OUT/steps.txt"
cp /tmp/lp9_warm/metadata.json "$OUT/metadata_warm.json" 2>/dev/null
python3 - "$OUT/warm.prof" > "$OUT/profile.txt" 2>&1 <<'PY'
import pstats, sys
p = pstats.Stats(sys.argv[1])
p.sort_stats("cumulative").print_stats(60)
p.sort_stats("tottime").print_stats(40)
PY
head -c 9000 "$OUT/profile.txt" | tail -c 7000
