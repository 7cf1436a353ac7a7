#!/bin/bash
cd /work/main
for i in 1 2; do
  echo "=== train run $i $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /work/bin/colonav-6fcb9e6 train configs/quickstart.toml --out /tmp/qsr/keep$i 2>&1 | tail -1
done
echo "end $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
