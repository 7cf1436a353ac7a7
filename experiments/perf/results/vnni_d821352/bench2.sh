#!/bin/bash
# The kernel alone: bench-depth of ae7f04e (int16 on AVX-512 ran the AVX2 int16 kernel) and
# d821352 (the VNNI kernel) alternating, --isas avx512, int16, head 56, batch 16, 2 threads,
# 3 rounds, nothing else running.
cd /work/main
A=/work/bin/colonav-ae7f04e; B=/work/bin/colonav-d821352
for r in 1 2 3; do
  for side in A B; do
    bin=${!side}
    echo "=== round $r $side ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 $bin bench-depth --threads 2 --batches 16 --models models/depth_c0_depthcolnet_fast.safetensors,models/depth_c0_depthcolnet_nav.safetensors --impls int16 --isas avx512 --head-size 56 --seconds 1 --repeats 3 2>&1 | grep '^| models'
  done
done
