#!/bin/bash
# A/B, one invocation: release builds of fb2f079 (before the camera change) and 6c3fc87 (camera merged),
# alternating, two rounds each: bare loop, t2 ground truth, t2 fast model int16.
cd /work/main
for round in 1 2; do
  for b in fb2f079 cam; do
    echo "=== round $round binary $b start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /work/bin/colonav-$b bench configs/quickstart.toml --only bare,t2 --updates 10 \
      --depth-weights models/depth_c0_depthcolnet_fast.safetensors --depth-precision int16 --depth-head-size 56 \
      --json /work/notes/e2e_cam/bench_${b}_r$round.json 2>/dev/null
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
