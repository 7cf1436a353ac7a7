#!/bin/bash
# The AVX-512 VNNI int16 kernel (d821352) on the 2-core AMD EPYC (Zen 5, AVX-512 + VNNI) VM of
# 2026-12-24, nothing else running; one invocation:
# 1. bench-depth of the d821352 release build: the paper preset's fast model and the navigation
#    model, int16 (and bf16 beside it), head 56, batch 8 / 16 / 32, 2 threads, the AVX2 int16
#    kernel (--isas avx2) against the VNNI one (--isas avx512), 5 rounds interleaved;
# 2. end to end, `colonav train configs/quickstart.toml`, 2 env actors x 8 envs: ground truth
#    (196 updates) and learned depth (fast model, int16, head 56, 40 updates), release builds of
#    ae7f04e (before) and d821352 (with the kernel) alternating, 3 rounds.
cd /work/main
A=/work/bin/colonav-ae7f04e; B=/work/bin/colonav-d821352
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg); $(grep -m1 'model name' /proc/cpuinfo); $(nproc) CPUs"
RAYON_NUM_THREADS=2 $B bench-depth --threads 2 --batches 8,16,32 --models models/depth_c0_depthcolnet_fast.safetensors,models/depth_c0_depthcolnet_nav.safetensors --impls int16,bf16 --isas avx2,avx512 --head-size 56 --seconds 0.5 --repeats 1 --rounds 5 --json /tmp/vnni_bench.json 2>&1 | sed -n '/summary/,$p'
echo "bench-depth end load $(cut -d' ' -f1-3 /proc/loadavg)"
for r in 1 2 3; do
  for side in A B; do
    bin=${!side}
    echo "=== round $r $side ground truth ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $bin train configs/quickstart.toml --out /tmp/vn_$side 2>&1 | tail -2
    rm -rf /tmp/vn_$side
    echo "=== round $r $side learned depth ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $bin train configs/quickstart.toml "${L[@]}" --max-updates 40 --out /tmp/vn_$side 2>&1 | tail -2
    rm -rf /tmp/vn_$side
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
