#!/bin/bash
# Learned depth end to end on the idle VM, same binary: ground truth, the presets' model (bf16) and the
# fast one (int16), head 56, 2 env actors x 8 envs (threads), 3 interleaved rounds, one invocation.
cd /work/main
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg); binary: release build of 6fcb9e6"
RAYON_NUM_THREADS=2 /work/bin/colonav-6fcb9e6 bench configs/quickstart.toml --only t2 --updates 10 --rounds 3 \
  --depth-weights models/depth_c0_depthcolnet_nav.safetensors --depth-precision bf16 --depth-head-size 56 \
  --json experiments/perf/results/quickstart_gt_6fcb9e6/learned_nav.json 2>/dev/null | grep -E "^\| actors|^start|^end"
RAYON_NUM_THREADS=2 /work/bin/colonav-6fcb9e6 bench configs/quickstart.toml --only t2 --updates 10 --rounds 3 \
  --depth-weights models/depth_c0_depthcolnet_fast.safetensors --depth-precision int16 --depth-head-size 56 \
  --json experiments/perf/results/quickstart_gt_6fcb9e6/learned_fast.json 2>/dev/null | grep -E "^\| actors"
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
