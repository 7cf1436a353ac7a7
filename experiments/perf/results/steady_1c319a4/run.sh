#!/bin/bash
# Issue 12's end-to-end goals, repeated: the main job (configs/quickstart.toml, 2 env actors x 8 envs)
# with ground truth (196 updates) and with learned depth (the paper preset's fast model, int16,
# head 56, 196 updates = the same 100,352 steps), release build of 1c319a4 (the session's final
# code), alternating, 5 rounds, on the Zen 5 VM with nothing else running.
cd /work/main
B=/work/bin/colonav-1c319a4
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
for r in 1 2 3 4 5; do
  echo "=== round $r ground truth load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $B train configs/quickstart.toml --out /tmp/st_gt 2>&1 | tail -2
  rm -rf /tmp/st_gt
  echo "=== round $r learned depth load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $B train configs/quickstart.toml "${L[@]}" --out /tmp/st_ld 2>&1 | tail -2
  rm -rf /tmp/st_ld
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
