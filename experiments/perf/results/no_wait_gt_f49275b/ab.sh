#!/bin/bash
# The README's main job (configs/quickstart.toml: 2 env actors x 8 envs, ground truth), before
# (A: release build of 5e41a5c, the inference actor waits up to runtime.max_wait_us = 2000 for the
# other actor's frames) and after (B: release build of f49275b, ground-truth requests answered at
# once), alternating, 4 rounds, one invocation, under /work/bin/quiet_all (background sweep paused).
cd /work/main
A=/work/bin/colonav-5e41a5c; B=/work/bin/colonav-f49275b
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
for r in 1 2 3 4; do
  for side in A B; do
    bin=${!side}
    echo "=== round $r $side ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $bin train configs/quickstart.toml --out /tmp/nw_$side 2>&1 | tail -2
    rm -rf /tmp/nw_$side
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
