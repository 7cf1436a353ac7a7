#!/bin/bash
# Session 19's end state (347cb9e: the VNNI int16 kernel, its asm inner loop, the constant-width
# epilogue for 32-, 16- and 8-column blocks) on the Zen 5 VM, nothing else running, one invocation:
# 1. bench-depth, fast + navigation models, int16 AVX-512, head 56, batch 16, 1 and 2 threads,
#    1d95e62 (no 8-column epilogue) and 347cb9e alternating, 4 rounds;
# 2. `colonav train configs/quickstart.toml` (2 env actors x 8 envs), ground truth (196 updates)
#    and learned depth (fast model int16 head 56, 40 updates), ae7f04e (the session's start) and
#    347cb9e alternating, 3 rounds.
cd /work/main
A=/work/bin/colonav-1d95e62; B=/work/bin/colonav-347cb9e; S=/work/bin/colonav-ae7f04e
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg); $(grep -m1 'model name' /proc/cpuinfo); $(nproc) CPUs"
for r in 1 2 3 4; do
  for t in 1 2; do
    for side in A B; do
      bin=${!side}
      echo "=== bench-depth round $r threads $t $side ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
      RAYON_NUM_THREADS=$t $bin bench-depth --threads $t --batches 16 --models models/depth_c0_depthcolnet_fast.safetensors,models/depth_c0_depthcolnet_nav.safetensors --impls int16 --isas avx512 --head-size 56 --seconds 1 --repeats 3 2>&1 | grep '^| models' | grep -v '%'
    done
  done
done
for r in 1 2 3; do
  for side in S B; do
    bin=${!side}
    echo "=== round $r $side ground truth ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $bin train configs/quickstart.toml --out /tmp/s19_$side 2>&1 | tail -2
    rm -rf /tmp/s19_$side
    echo "=== round $r $side learned depth ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $bin train configs/quickstart.toml "${L[@]}" --max-updates 40 --out /tmp/s19_$side 2>&1 | tail -2
    rm -rf /tmp/s19_$side
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
