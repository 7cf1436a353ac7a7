#!/bin/bash
cd /work/main
for c in configs/quickstart.toml experiments/perf/results/e2e_fast_fb2f079/quickstart_inference_threads_1.toml; do
echo "== $c start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 /work/bin/colonav-fb2f079 bench $c --only t2 --updates 10 --rounds 2 \
  --depth-weights models/depth_c0_depthcolnet_fast.safetensors --depth-precision int16 --depth-head-size 56 2>/dev/null | grep "^| actors"
done
