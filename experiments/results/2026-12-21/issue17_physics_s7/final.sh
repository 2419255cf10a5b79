#!/bin/bash
cd /work/main
for MODE in "" "--timed"; do
  /work/main/out/p7/paired.sh "$MODE"
done
