#!/bin/bash
# End to end with learned depth after this VM's camera and contact speed-ups: ground truth, the presets'
# navigation model (bf16) and the fast one (int16), head 56, synchronous trainer and 2 env actors x 8 envs
# (threads), 2 rounds interleaved, one invocation; release build of 3f72e50; background jobs paused (quiet_all).
cd /work/main
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg); binary: release build of 3f72e50"
RAYON_NUM_THREADS=2 /work/bin/colonav-3f72e50 bench configs/quickstart.toml --only sync,t2 --updates 10 --rounds 2 \
  --depth-weights models/depth_c0_depthcolnet_nav.safetensors --depth-weights models/depth_c0_depthcolnet_fast.safetensors \
  --depth-precision bf16,int16 --depth-head-size 56 --json experiments/perf/results/e2e_fast_3f72e50/bench.json
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
