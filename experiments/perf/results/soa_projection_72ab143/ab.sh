#!/bin/bash
cd /work/main
for round in 1 2 3; do
 for b in 6fcb9e6 soaproj; do
  echo "=== round $round $b $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /work/bin/colonav-$b train configs/quickstart.toml --out /tmp/sp/run 2>&1 | tail -1 | cut -c1-130
  rm -rf /tmp/sp/run
 done
done
