#!/usr/bin/env bash
# ab.sh ROUNDS BIN... (bash ab.sh 6 colonav-b9a1f1f colonav-15632e8 colonav-fused > ab.out): bench-depth of the fast model, int16 AVX-512, batch 16, head 56, 1 and 2 threads, builds alternating
set -euo pipefail
cd /work/main
rounds=$1; shift
for round in $(seq "$rounds"); do
  for b in "$@"; do
    for t in 1 2; do
      r=$(RAYON_NUM_THREADS=$t "$b" bench-depth --threads $t --batches 16 --models models/depth_c0_depthcolnet_fast.safetensors --impls int16 --isas avx512 --head-size 56 --seconds 1 --repeats 3 2>&1 | grep "fast.*int16 | avx512" | awk -F'|' '{print $9}')
      echo "round $round $(basename $b) threads $t maps/s $r load $(cut -d' ' -f1 /proc/loadavg)"
    done
  done
done
