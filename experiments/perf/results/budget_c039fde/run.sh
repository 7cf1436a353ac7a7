#!/bin/bash
# Issue 12's ratio goal (learned depth <= 2.5x ground truth, same run) as a CPU budget, at c039fde
# (release build, /work/bin/colonav-c039fde): per round, the main job (configs/quickstart.toml,
# 2 env actors x 8 envs, 196 updates = 100,352 env steps) with ground truth and with learned
# depth (the paper preset's fast model, int16, head 56), each under /usr/bin/time (CPU seconds),
# then the depth engine alone on one pinned thread (bench-depth, batch 4 = a rollout request).
# 3 rounds, nothing else running. Usage: bash run.sh > run.out
cd "$(dirname "$0")/../../../.."
BIN=/work/bin/colonav-c039fde
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg) $(lscpu | grep 'Model name' | tr -s ' ')"
for r in 1 2 3; do
  echo "=== round $r ground truth load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $BIN train configs/quickstart.toml --out /tmp/bud_gt 2>&1 | tail -2
  rm -rf /tmp/bud_gt
  echo "=== round $r learned depth load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $BIN train configs/quickstart.toml "${L[@]}" --out /tmp/bud_ld 2>&1 | tail -2
  rm -rf /tmp/bud_ld
  echo "=== round $r depth engine, 1 thread pinned, batch 4 load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=1 taskset -c 1 $BIN bench-depth --threads 1 --models models/depth_c0_depthcolnet_fast.safetensors --impls int16 --batches 4 --head-size 56 --seconds 2 --repeats 3 2>&1 | grep '^| models'
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
