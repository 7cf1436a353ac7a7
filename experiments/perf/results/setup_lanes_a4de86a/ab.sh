#!/usr/bin/env bash
# The main job with release builds of 20c3bc3 (A: before) and a4de86a (B: the candidate batch
# keeps each lane's raster set-up), alternating, 3 rounds, run under /work/bin/quiet_all.
# Usage: bash ab.sh > ab.out 2>&1
cd "$(git rev-parse --show-toplevel)"
for round in 1 2 3; do
  for side in A B; do
    bin=/work/bin/colonav-20c3bc3; [ $side = B ] && bin=/work/bin/colonav-a4de86a
    rm -rf /tmp/ab_run
    echo "== round $round $side ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P" $bin train configs/quickstart.toml --out /tmp/ab_run 2>&1 | grep -E 'steps/s|cpu'
  done
done
