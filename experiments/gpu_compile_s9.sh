#!/usr/bin/env bash
# Issue 18 item 1, session 9: the default solver-domain dataset (2,000 + 500 labels, one chunk)
# with the GPU kernel, cold (empty JAX and stage caches) and then warm (the same caches), and
# with MuJoCo C on the same host's CPU as the baseline; every stage compilation (or stage-cache
# load) printed by experiments/count_kernel_compiles.py. Fits one 600 s device call. Usage, on the
# GPU machine, repository root, carried wheels installed (BENCHMARKS.md "Issue 18"):
#   OUT=dir bash experiments/gpu_compile_s9.sh
# Writes $OUT/steps.txt (rc and wall per run), $OUT/{cold,warm,cpu}.log, $OUT/metadata_*.json and
# $OUT/compare.txt (label agreement: GPU cold vs warm must be equal; GPU vs CPU success rates).
set -u
OUT=${OUT:-gpu_out}
mkdir -p "$OUT"
ulimit -s unlimited
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export MJX_REORIENT_JAX_CACHE=/tmp/mjc_s9 JAX_COMPILATION_CACHE_DIR=/tmp/mjc_s9
rm -rf /tmp/mjc_s9 /tmp/ls9_*
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$OUT/steps.txt"
for spec in cold:gpu:${COLD_S:-260} warm:gpu:${WARM_S:-120} cpu:cpu:${CPU_S:-150}; do
  IFS=: read -r tag be lim <<< "$spec"
  s=$(date +%s.%N)
  timeout "$lim" python3 experiments/count_kernel_compiles.py labels --n 2000 --n-test 500 \
    --backend "$be" --chunk-size 2500 --out "/tmp/ls9_$tag" --no-progress > "$OUT/$tag.log" 2>&1
  rc=$?
  echo "$tag rc=$rc wall $(python3 -c "import time; print(round(time.time() - $s, 1))") s" \
    | tee -a "$OUT/steps.txt"
  grep -E "^compile |^rc " "$OUT/$tag.log" | tail -n 30
  cp "/tmp/ls9_$tag/metadata.json" "$OUT/metadata_$tag.json" 2>/dev/null
  echo "$tag: stage cache entries $(ls /tmp/mjc_s9/stages 2>/dev/null | wc -l)" | tee -a "$OUT/steps.txt"
done
python3 - > "$OUT/compare.txt" 2>&1 <<'EOF'
import glob
import numpy as np
def load(tag):
    files = sorted(glob.glob(f"/tmp/ls9_{tag}/chunks/*.npz"))
    if not files:
        return None
    parts = [np.load(f, allow_pickle=True) for f in files]
    return {k: np.concatenate([p[k] for p in parts]) for k in ("index", "success", "cost")}
runs = {t: load(t) for t in ("cold", "warm", "cpu")}
for t, r in runs.items():
    print(t, "missing" if r is None else f"{len(r['index'])} labels, success {r['success'].mean():.4f}")
a, b = runs["cold"], runs["warm"]
if a is not None and b is not None:
    print("cold == warm:", all(np.array_equal(a[k], b[k]) for k in a))
c = runs["cpu"]
if a is not None and c is not None:
    print("gpu vs cpu feasibility agreement:", float(np.mean(a["success"] == c["success"])))
EOF
cat "$OUT/compare.txt"
