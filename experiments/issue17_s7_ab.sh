#!/bin/bash
# Paired first plans of two code trees (issue 17 session 7, BENCHMARKS.md "Issue 17 unsolved,
# session 7"): per problem a fresh process and an empty cache per arm, the arms one after the
# other, alternating which goes first; the 1-min load average logged before each.
#   BEFORE=/tmp/snap_a AFTER=/tmp/snap_b bash experiments/issue17_s7_ab.sh OUTDIR P1.json P2.json ...
# FLIP=1: the other arm first on every problem (a second run in the reversed order).
set -u
out=$1; shift
root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$out"
i=0
for p in "$@"; do
  if [ $(((i + ${FLIP:-0}) % 2)) -eq 0 ]; then arms="before after"; else arms="after before"; fi
  for a in $arms; do
    if [ "$a" = before ]; then code=$BEFORE; else code=$AFTER; fi
    c=$(mktemp -d)
    echo "$(date -u +%T) $(cut -d' ' -f1-3 /proc/loadavg) $(basename "$p") $a" >> "$out/log.txt"
    MJX_REORIENT_CACHE=$c PYTHONPATH=$code timeout 120 nice -n 10 "$root/.venv/bin/python" \
      "$root/experiments/issue17_s7_first.py" "$p" --budget 10 --out "$out/$a.csv" >> "$out/$a.log" 2>&1
    rm -rf "$c"
  done
  i=$((i + 1))
done
echo "$(date -u +%T) $(cut -d' ' -f1-3 /proc/loadavg) done" >> "$out/log.txt"
