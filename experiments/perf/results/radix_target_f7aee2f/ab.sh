#!/bin/bash
# A/B, one invocation: release builds of d4fdd0a (the depth-quantile rank by select_nth_unstable_by) and f7aee2f
# (by radix selection), alternating, three rounds: the bare loop's "target (one frame)" column (the target timed
# alone on the final frames, 200 repetitions) and its steps/s.
OUT=${OUT:?output dir}
cd /work/main
for round in 1 2 3; do
  for b in d4fdd0a f7aee2f; do
    echo "=== round $round binary $b start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /work/bin/colonav-$b bench configs/quickstart.toml --only bare --updates 10 \
      --json $OUT/bench_${b}_r$round.json 2>/dev/null
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
