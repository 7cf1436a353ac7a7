#!/bin/bash
cd /work/main
for m in 16 4; do
echo "== envs per actor $m, load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 /work/bin/colonav-fb2f079 bench configs/quickstart.toml --only t2 --updates 10 --envs-per-actor $m \
  --depth-weights models/depth_c0_depthcolnet_fast.safetensors --depth-precision int16 --depth-head-size 56 2>/dev/null | grep "^| actors"
done
