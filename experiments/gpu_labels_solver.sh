#!/usr/bin/env bash
# Issue 10 on one GPU, one device call: the default solver-domain dataset through the CLI with a
# cold and then a warm JAX compilation cache (`mjx-reorient labels --n 10000 --n-test 2500
# --backend gpu`), peak GPU memory (nvidia-smi every 0.5 s) and peak host memory (/usr/bin/time
# or ru_maxrss). Usage (GPU machine, repository root): OUT=dir bash experiments/gpu_labels_solver.sh
set -u
OUT=${OUT:-gpu_out}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export MJX_REORIENT_JAX_CACHE=${MJX_REORIENT_JAX_CACHE:-/tmp/mjx_cache_$$}
rm -rf "$MJX_REORIENT_JAX_CACHE"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
python3 -c "import jax; print(jax.__version__, jax.devices())" >> "$OUT/gpu.txt" 2>&1
(while true; do nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits >> "$OUT/gpu_mem.txt"; sleep 0.5; done) &
sampler=$!
for run in ${RUNS:-cold warm}; do
  start=$(date +%s.%N)
  timeout "${RUN_S:-250}" python3 - "$run" <<'PY' > "$OUT/$run.log" 2>&1
import resource, sys, time
from mjx_reorient.cli.main import main
t0 = time.perf_counter()
rc = main(["labels", "--n", "10000", "--n-test", "2500", "--backend", "gpu", "--no-progress",
           "--out", f"/tmp/labels_{sys.argv[1]}"])
print(f"rc={rc} wall_s={time.perf_counter() - t0:.1f} "
      f"peak_host_rss_gib={resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f}")
PY
  echo "$run rc=$? $(python3 -c "import time; print(round(time.time() - $start, 1))") s" >> "$OUT/steps.txt"
  cp "/tmp/labels_$run/metadata.json" "$OUT/metadata_$run.json" 2>/dev/null
done
kill $sampler
echo "peak_gpu_mib $(sort -n "$OUT/gpu_mem.txt" | tail -1)" >> "$OUT/steps.txt"
cat "$OUT/steps.txt"
