#!/bin/bash
# Issue 12's end-to-end goals at 15632e8 (this session's last engine change), beside the previous
# session's final build: the main job (configs/quickstart.toml, 2 env actors x 8 envs, 196 updates
# = 100,352 env steps) with ground truth (15632e8) and with learned depth (the paper preset's fast
# model, int16, head 56) by 1c319a4 and by 15632e8, alternating, 4 rounds, release builds,
# nothing else running. Usage: bash run.sh > run.out
cd "$(dirname "$0")/../../../.."
NEW=/work/bin/colonav-15632e8; OLD=/work/bin/colonav-1c319a4
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
for r in 1 2 3 4; do
  echo "=== round $r ground truth 15632e8 load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $NEW train configs/quickstart.toml --out /tmp/st_gt 2>&1 | tail -2
  rm -rf /tmp/st_gt
  for b in "$OLD" "$NEW"; do
    echo "=== round $r learned depth ${b##*-} load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $b train configs/quickstart.toml "${L[@]}" --out /tmp/st_ld 2>&1 | tail -2
    rm -rf /tmp/st_ld
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
