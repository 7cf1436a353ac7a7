#!/usr/bin/env bash
# The GEMM epilogue changes of session 19 (1d95e62, 347cb9e, a4de7e0) on the AVX2 kernels:
# release builds of ae7f04e (before) and b9a1f1f (after; its engine is a4de7e0's), the engine
# forced to the AVX2 kernel family (`--isas avx2`) on this AVX-512 CPU, alternating, $ROUNDS rounds (default 3).
# Usage: run.sh BIN_BEFORE BIN_AFTER > run.out
set -euo pipefail
cd "$(dirname "$0")/../../../.."
before="$1"; after="$2"
export RAYON_NUM_THREADS=2
for round in $(seq "${ROUNDS:-3}"); do
  for b in "$before" "$after"; do
    echo "=== round $round: $b ($(date -u +%H:%M:%S), load: $(cut -d' ' -f1-3 /proc/loadavg))"
    "$b" bench-depth --threads 2 --batches 16 \
      --models models/depth_c0_depthcolnet_fast.safetensors,models/depth_c0_depthcolnet_nav.safetensors \
      --impls f32,bf16,int16 --isas avx2 --head-size 56 --seconds 1 --repeats 3 2>&1 | grep -v '^$'
  done
done
echo "=== end ($(date -u +%H:%M:%S), load: $(cut -d' ' -f1-3 /proc/loadavg))"
