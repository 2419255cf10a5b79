#!/bin/bash
cd /work/main
for S in novel_dev2 novel_dev novel_dev3; do for T in before after; do
  SNAP=/tmp/snap_s9p_$T; [ $T = after ] && SNAP=/tmp/snap_s9p_after2
  echo "timed $T $S start $(date -u +%T) $(cat /proc/loadavg)" >> out/s9p/times_timed.log
  PYTHONPATH=$SNAP nice -n 10 .venv/bin/python $SNAP/experiments/i17_physics.py exec out/s9p/$T/$S/plans --timed --out out/s9p/$T/$S/phys_timed.csv > out/s9p/$T/$S/phys_timed.log 2>&1
done; done
echo "timed end $(date -u +%T) $(cat /proc/loadavg)" >> out/s9p/times_timed.log
