#!/bin/bash
cd /work/main
rm -rf /tmp/e2e2/run_cpu
echo "start load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 /usr/bin/time -f "wall %e s user %U s sys %S s cpu %P" /work/bin/colonav-fb2f079 train configs/quickstart.toml --out /tmp/e2e2/run_cpu \
  --set nav.depth_source=model --set nav.depth_weights=$PWD/models/depth_c0_depthcolnet_fast.safetensors --set nav.depth_precision=int16 --set nav.depth_head_size=56 --set train.total_steps=30720 2>&1 | grep -E "wall|sps|error" | tail -4
