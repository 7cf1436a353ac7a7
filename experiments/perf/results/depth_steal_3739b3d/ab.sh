#!/bin/bash
# Learned depth end to end (configs/quickstart.toml with the fast model, int16, head 56: the paper
# preset's depth), 2 env actors x 8 envs, 40 updates, three depth pools alternating, 4 rounds, then
# bench-depth (the same pools) for each, one invocation under /work/bin/quiet_all (sweep paused):
# A = release build of f49275b: one fixed contiguous part per worker (2 workers);
# B = release build of 7fe28e4: one-frame tasks, work stealing;
# C = release build of 3739b3d: two tasks per worker (tasks of ceil(n/4) frames), work stealing.
cd /work/main
A=/work/bin/colonav-f49275b; B=/work/bin/colonav-7fe28e4; C=/work/bin/colonav-3739b3d
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
for r in 1 2 3 4; do
  for side in A B C; do
    bin=${!side}
    echo "=== round $r $side ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $bin train configs/quickstart.toml "${L[@]}" --max-updates 40 --out /tmp/ds_$side 2>&1 | tail -2
    rm -rf /tmp/ds_$side
  done
done
for r in 1 2; do
for side in A B C; do
  bin=${!side}
  echo "=== bench-depth round $r $side load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 $bin bench-depth --threads 2 --batches 4,8,16 --models models/depth_c0_depthcolnet_fast.safetensors --impls int16 --head-size 56 --repeats 3 2>&1 | grep '^| models'
done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
