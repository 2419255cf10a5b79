#!/bin/bash
# Side-by-side first plans of two code trees on novel_dev (issue 17, BENCHMARKS.md "Issue 17:
# unsolved problems"): per problem a fresh process and cache per arm, the arms one after the
# other, alternating which goes first; the 1-min load average logged before each.
#   BEFORE=/tmp/snap_a AFTER=/tmp/snap_b bash experiments/issue17_unsolved_ab.sh OUTDIR P1 P2 ...
set -u
out=$1; shift
root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$out/before" "$out/after"
i=0
for p in "$@"; do
  if [ $((i % 2)) -eq 0 ]; then arms="before after"; else arms="after before"; fi
  for a in $arms; do
    if [ "$a" = before ]; then code=$BEFORE; else code=$AFTER; fi
    c=$(mktemp -d)
    echo "$(date -u +%T) $(cut -d' ' -f1-3 /proc/loadavg) $p $a" >> "$out/log.txt"
    MJX_REORIENT_CACHE=$c PYTHONPATH=$code nice -n 10 "$root/.venv/bin/python" \
      "$root/experiments/issue17_eval.py" --problems "$root/experiments/problems/novel_dev/problems" \
      --solver anytime --budget 10 --no-execute --only "$p" --out "$out/$a/$p.csv" > "$out/$a/$p.log" 2>&1
    rm -rf "$c"
  done
  i=$((i + 1))
done
echo "$(date -u +%T) $(cut -d' ' -f1-3 /proc/loadavg) done" >> "$out/log.txt"
