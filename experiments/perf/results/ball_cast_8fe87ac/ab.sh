#!/bin/bash
# A/B, one invocation: release builds of acc75d3 (before: depth-only frames, GJK ball-triangle casts) and 8fe87ac (closed-form ball-triangle casts), alternating, two rounds:
# bare loop and t2 with ground-truth depth (quickstart config: depth-quantile target, so frames are read as depth alone).
B=${B:?binary suffix of the change}
OUT=${OUT:?output dir}
cd /work/main
for round in 1 2 3; do
  for b in acc75d3 $B; do
    echo "=== round $round binary $b start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /work/bin/colonav-$b bench configs/quickstart.toml --only bare,t2 --updates 10 \
      --json $OUT/bench_${b}_r$round.json 2>/dev/null
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
