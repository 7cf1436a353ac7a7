#!/bin/bash
# The main job with ground truth and with the paper preset's fast model (int16, head 56), release
# builds of 53ca986 (before) and 9269e5c (narrow int16 panels) alternating, one e2e.sh round each,
# ROUNDS times: bash experiments/perf/results/e2e_9269e5c/run.sh > experiments/perf/results/e2e_9269e5c/e2e.out
cd "$(dirname "$0")/../../../.."
for r in $(seq 1 ${ROUNDS:-3}); do for b in 53ca986 9269e5c; do
  echo "##### round $r build $b"
  ROUNDS=1 BIN=/work/bin/colonav-$b bash experiments/perf/results/nav_cheaper_c039fde/e2e.sh fast=models/depth_c0_depthcolnet_fast.safetensors@56
done; done
