#!/bin/bash
# A/B, one invocation: release builds of d3fe9a4 (before this session's ground-truth changes) and d4fdd0a
# (depth-only frames, closed-form shape casts, depth-only policy evaluation), alternating, two rounds:
# bare loop, synchronous trainer (the sweeps' engine) and t2, ground-truth depth, quickstart config.
OUT=${OUT:?output dir}
cd /work/main
for round in 1 2; do
  for b in d3fe9a4 d4fdd0a; do
    echo "=== round $round binary $b start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /work/bin/colonav-$b bench configs/quickstart.toml --only bare,sync,t2 --updates 10 \
      --json $OUT/bench_${b}_r$round.json 2>/dev/null
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
