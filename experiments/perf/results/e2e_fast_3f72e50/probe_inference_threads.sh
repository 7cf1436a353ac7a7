#!/bin/bash
cd /work/main
for round in 1 2 3 4 5 6; do
for c in configs/quickstart.toml experiments/perf/results/e2e_fast_3f72e50/quickstart_inference_threads_4.toml; do
echo "== round $round $c start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 /work/bin/colonav-3f72e50 bench $c --only t2 --updates 10 \
  --depth-weights models/depth_c0_depthcolnet_fast.safetensors --depth-precision int16 --depth-head-size 56 2>/dev/null | grep "^| actors" | cut -d'|' -f2-4,13-16
done; done
