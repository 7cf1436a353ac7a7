#!/bin/bash
# The learned-depth main job (configs/quickstart.toml, 2 env actors x 8 envs, the paper preset's
# fast model, int16, head 56, 196 updates = 100,352 env steps), release builds of 15632e8 (targets
# on the inference actor after each batch) and 9add63e (each frame's target on its depth worker),
# alternating, 3 rounds, plus the per-thread CPU seconds of each run (/proc/<pid>/task/*/stat,
# utime+stime, read 1 s before the end). Usage: bash run.sh > run.out
cd "$(dirname "$0")/../../../.."
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
for r in 1 2 3; do for c in 15632e8 9add63e; do
  echo "=== round $r $c load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /work/bin/colonav-$c train configs/quickstart.toml "${L[@]}" --out /tmp/tw_run > /tmp/tw.log 2>&1 &
  p=$!; last=""
  while kill -0 $p 2>/dev/null; do
    snap=$(for t in /proc/$p/task/*; do echo "$(cat $t/comm 2>/dev/null) $(awk '{print ($14+$15)/100}' $t/stat 2>/dev/null)"; done | sort -k2 -g -r | head -6 | tr '\n' ';')
    [ -n "$snap" ] && last="$snap"; sleep 1
  done
  wait $p || true
  tail -1 /tmp/tw.log | sed 's/; checkpoint.*//'
  echo "threads (CPU s): $last"
  rm -rf /tmp/tw_run
done; done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
