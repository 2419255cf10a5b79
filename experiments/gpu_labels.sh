#!/usr/bin/env bash
# The GPU runs of issue 4 in one device call (see BENCHMARKS.md): batched planner vs OMPL on one
# query set, the default PCE dataset through the CLI, and collision-kernel throughput.
# Usage (on the GPU machine, repository root): OUT=dir bash experiments/gpu_labels.sh [steps]
# Steps: planner labels dataset collision (default: labels dataset collision). Each step has its
# own time limit. planner (issue 10): compacted vs uncompacted planner on the same 10k queries,
# OMPL on 1,000 of them, the MuJoCo C audit of 2,000 paths, a stacked 4-scene kernel.
set -u
OUT=${OUT:-gpu_out}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
# One compilation cache for the steps (each step is its own process).
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}
steps=${*:-labels dataset collision}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
python3 -c "import jax; print(jax.__version__, jax.devices())" >> "$OUT/gpu.txt" 2>&1
for step in $steps; do
  start=$(date +%s)
  case $step in
    planner)
      timeout "${PLANNER_S:-480}" python3 experiments/bench_labels.py --gpu --n-cpu 0 \
        --n-gpu "${N_GPU:-10000}" --batch-gpu "${BATCH_GPU:-4096}" --out "$OUT/planner.json" \
        --audit 2000 --repeats "${REPEATS:-2}" --stack-scenes "${STACK:-0}" > "$OUT/planner.log" 2>&1 ;;
    labels)
      timeout "${LABELS_S:-230}" python3 experiments/bench_labels.py --gpu --n-cpu 0 \
        --n-gpu "${N_GPU:-10000}" --batch-gpu "${BATCH_GPU:-4096}" --out "$OUT/labels.json" \
        ${DENSE_LIMIT:+--dense-limit "$DENSE_LIMIT"} \
        > "$OUT/labels.log" 2>&1 ;;
    dataset)
      timeout "${DATASET_S:-170}" python3 -m mjx_reorient.cli.main labels --n 10000 --n-test 2500 \
        --backend gpu --batch-size "${BATCH_GPU:-4096}" --out "$OUT/dataset" --no-progress \
        > "$OUT/dataset.log" 2>&1
      rm -f "$OUT"/dataset/chunk-*.npz.tmp ;;
    collision)
      timeout "${COLLISION_S:-150}" python3 experiments/bench_collision.py --out "$OUT/collision.json" \
        ${COLLISION_ARGS:---skip-mjx} > "$OUT/collision.log" 2>&1 ;;
  esac
  echo "$step rc=$? $(( $(date +%s) - start )) s" >> "$OUT/steps.txt"
done
cat "$OUT/steps.txt"
