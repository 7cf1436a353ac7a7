#!/bin/bash
# One thread and two, the same two builds alternating, int16 AVX-512, head 56, batch 16, 3 rounds.
cd /work/main
A=/work/bin/colonav-ae7f04e; B=/work/bin/colonav-1d95e62
for r in 1 2 3; do
  for t in 1 2; do
    for side in A B; do
      bin=${!side}
      echo "=== round $r threads $t $side ($bin) load $(cut -d' ' -f1-3 /proc/loadavg)"
      RAYON_NUM_THREADS=$t $bin bench-depth --threads $t --batches 16 --models models/depth_c0_depthcolnet_fast.safetensors,models/depth_c0_depthcolnet_nav.safetensors --impls int16 --isas avx512 --head-size 56 --seconds 1 --repeats 3 2>&1 | grep '^| models' | grep -v '%'
    done
  done
done
