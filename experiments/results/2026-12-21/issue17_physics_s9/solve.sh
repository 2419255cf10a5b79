#!/bin/bash
# usage: solve.sh SNAP TAG [SETS...]  (solves each set with a cold cache, then physics on each)
SNAP=$1; TAG=$2; shift 2; SETS=${@:-novel_dev3 novel_dev novel_dev2}; cd /work/main
for S in $SETS; do
  rm -rf out/s9p/$TAG/$S/cache; mkdir -p out/s9p/$TAG/$S
  echo "start $S $(date -u +%T) $(cat /proc/loadavg)" >> out/s9p/$TAG/times.log
  MJX_REORIENT_CACHE=out/s9p/$TAG/$S/cache PYTHONPATH=$SNAP nice -n 10 .venv/bin/python $SNAP/experiments/i17_physics.py solve \
    --problems experiments/problems/$S/problems --out out/s9p/$TAG/$S/plans --budget 10 > out/s9p/$TAG/$S/solve.log 2>&1
  echo "solved $S $(date -u +%T) $(cat /proc/loadavg)" >> out/s9p/$TAG/times.log
  PYTHONPATH=$SNAP nice -n 10 .venv/bin/python $SNAP/experiments/i17_physics.py exec out/s9p/$TAG/$S/plans --out out/s9p/$TAG/$S/phys.csv > out/s9p/$TAG/$S/phys.log 2>&1
  echo "phys $S $(date -u +%T) $(cat /proc/loadavg)" >> out/s9p/$TAG/times.log
done
