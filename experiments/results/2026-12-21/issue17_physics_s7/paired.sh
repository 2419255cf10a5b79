#!/bin/bash
# paired physics: the same plans, before (00bd24d) then after (6f269bd), measured by after's i17_physics.py
cd /work/main
MODE="$1"   # "" or "--timed"
S=/tmp/snap_p7_after/experiments/i17_physics.py
for set in dev2:out/dev2/plans dev:out/i17p/plans_off2; do
  name=${set%%:*}; plans=${set#*:}
  for t in before after; do
    tag=${name}_${t}${MODE:+_timed}
    echo "$tag start $(date -u +%H:%M:%S) $(cat /proc/loadavg)" >> out/p7/paired.log
    PYTHONPATH=/tmp/snap_p7_$t nice -n 10 .venv/bin/python $S exec $plans $MODE --out out/p7/$tag.csv > out/p7/$tag.log 2>&1
    tail -1 out/p7/$tag.log >> out/p7/paired.log
    echo "$tag end $(date -u +%H:%M:%S) $(cat /proc/loadavg)" >> out/p7/paired.log
  done
done
