#!/bin/bash
cd /work/main  # /work/bin/colonav-<commit>: release builds of those commits
for round in 1 2; do
 for b in fb2f079 3f72e50; do
  echo "=== round $round binary $b start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /work/bin/colonav-$b bench configs/quickstart.toml --only t2 --updates 10 \
    --depth-weights models/depth_c0_depthcolnet_fast.safetensors --depth-precision int16 --depth-head-size 56 2>/dev/null | grep -E "^\| actors"
 done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
