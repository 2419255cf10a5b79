#!/bin/bash
# usage: solve.sh SNAP TAG   (solves novel_dev and novel_dev2 with a cold cache, then physics)
SNAP=$1; TAG=$2; cd /work/main
for S in novel_dev novel_dev2; do
  rm -rf out/g8/$TAG/$S/cache
  mkdir -p out/g8/$TAG/$S
  echo "start $S $(date -u +%T) $(cat /proc/loadavg)" >> out/g8/$TAG/times.log
  MJX_REORIENT_CACHE=out/g8/$TAG/$S/cache PYTHONPATH=$SNAP nice -n 10 .venv/bin/python $SNAP/experiments/i17_physics.py solve \
    --problems experiments/problems/$S/problems --out out/g8/$TAG/$S/plans --budget 10 > out/g8/$TAG/$S/solve.log 2>&1
  echo "solved $S $(date -u +%T) $(cat /proc/loadavg)" >> out/g8/$TAG/times.log
done
for S in novel_dev novel_dev2; do
  PYTHONPATH=$SNAP nice -n 10 .venv/bin/python $SNAP/experiments/i17_physics.py exec out/g8/$TAG/$S/plans --out out/g8/$TAG/$S/phys.csv > out/g8/$TAG/$S/phys.log 2>&1
  echo "phys $S $(date -u +%T) $(cat /proc/loadavg)" >> out/g8/$TAG/times.log
done
