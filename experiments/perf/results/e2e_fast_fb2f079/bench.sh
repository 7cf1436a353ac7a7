#!/bin/bash
cd /work/main
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg); binary: release build of fb2f079"
RAYON_NUM_THREADS=2 /work/bin/colonav-fb2f079 bench configs/quickstart.toml --only t2 --updates 10 --rounds 2 \
  --depth-weights models/depth_c0_depthcolnet_nav.safetensors --depth-weights models/depth_c0_depthcolnet_fast.safetensors \
  --depth-precision bf16,int16 --depth-head-size 56 --json /tmp/e2e2/bench.json
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
