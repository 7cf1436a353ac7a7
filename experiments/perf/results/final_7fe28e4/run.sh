#!/bin/bash
# End of session 17: the README's main job (ground truth) and the same with the paper preset's
# depth (fast model int16 head 56, 40 updates), 3 interleaved rounds, release build of 7fe28e4
# (the runtime code of main at 8ee2a60), one invocation under /work/bin/quiet_all (sweep paused).
cd /work/main
BIN=/work/bin/colonav-7fe28e4
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
for r in 1 2 3; do
  echo "=== round $r ground truth load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P wall %e s" $BIN train configs/quickstart.toml --out /tmp/fin 2>&1 | tail -2; rm -rf /tmp/fin
  echo "=== round $r learned (fast int16) load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P wall %e s" $BIN train configs/quickstart.toml "${L[@]}" --max-updates 40 --out /tmp/fin 2>&1 | tail -2; rm -rf /tmp/fin
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
