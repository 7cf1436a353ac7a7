#!/bin/bash
# A/B of the int16 engine before (53ca986) and after the narrow panels, integer row offsets and
# copied row scales: bench-depth of the paper preset's fast model (int16, head 56, batch 16),
# 1 thread and 2 threads, release builds alternating, ROUNDS rounds; the load beside every row.
# Same bits: depth-eval JSON of both builds identical (but the commit field).
ROUNDS=${ROUNDS:-4}
M=/work/main/models/depth_c0_depthcolnet_fast.safetensors
for r in $(seq 1 $ROUNDS); do for b in 53ca986 ${NEW:-narrow2}; do for t in 1 2; do
  row=$(RAYON_NUM_THREADS=$t /work/bin/colonav-$b bench-depth --threads $t --batches 16 --models $M --impls int16 --head-size 56 --seconds 3 --repeats 1 2>/dev/null | grep -E '^\| .*fast' | tr '\n' ' ')
  echo "round $r $b threads $t load $(cut -d' ' -f1 /proc/loadavg): $row"
done; done; done
