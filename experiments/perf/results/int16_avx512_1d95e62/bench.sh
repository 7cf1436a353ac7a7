#!/bin/bash
# The session-19 depth-engine changes together (VNNI int16 kernel d821352, its inline-asm inner
# loop ae1aba5, the constant-width epilogue 1d95e62) against ae7f04e, on the Zen 5 VM, nothing
# else running; one invocation, the two release builds alternating:
# 1. bench-depth, fast + navigation models, int16 and bf16, AVX2 and AVX-512 kernels, head 56,
#    batch 16, 2 threads, 4 rounds;
# 2. `colonav train configs/quickstart.toml` (2 env actors x 8 envs): ground truth (196 updates)
#    and learned depth (fast model, int16, head 56, 40 updates), 3 rounds.
cd /work/main
A=/work/bin/colonav-ae7f04e; B=/work/bin/colonav-1d95e62
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg); $(grep -m1 'model name' /proc/cpuinfo); $(nproc) CPUs"
for r in 1 2 3 4; do
  for side in A B; do
    bin=${!side}
    echo "=== bench-depth round $r $side ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 $bin bench-depth --threads 2 --batches 16 --models models/depth_c0_depthcolnet_fast.safetensors,models/depth_c0_depthcolnet_nav.safetensors --impls int16,bf16 --isas avx2,avx512 --head-size 56 --seconds 1 --repeats 3 2>&1 | grep '^| models' | grep -v '%'
  done
done
for r in 1 2 3; do
  for side in A B; do
    bin=${!side}
    echo "=== round $r $side ground truth ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $bin train configs/quickstart.toml --out /tmp/ia_$side 2>&1 | tail -2
    rm -rf /tmp/ia_$side
    echo "=== round $r $side learned depth ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $bin train configs/quickstart.toml "${L[@]}" --max-updates 40 --out /tmp/ia_$side 2>&1 | tail -2
    rm -rf /tmp/ia_$side
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
