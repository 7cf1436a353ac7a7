#!/bin/bash
# perf shares of the two small-op changes (d27e18a: quantize_rows_into in groups of rows;
# 1c319a4: bilinear with 8 channels a constant) against 347cb9e (neither), 1-thread bench-depth of the
# fast model (int16, head 56, batch 16, 4 s), release builds alternating, 3 rounds, Zen 5 VM.
# Shares within one run are read, not speeds: this VM's speed drifts by up to 1.5x minute to minute.
cd /tmp
for r in 1 2 3; do for b in 347cb9e 1c319a4; do
  RAYON_NUM_THREADS=1 perf record -q -o /tmp/pp.data /work/bin/colonav-$b bench-depth --threads 1 --batches 16 --models /work/main/models/depth_c0_depthcolnet_fast.safetensors --impls int16 --head-size 56 --seconds 4 --repeats 1 2>/dev/null >/dev/null
  echo "$b load $(cut -d' ' -f1 /proc/loadavg): $(perf report -i /tmp/pp.data --no-children --sort symbol --stdio 2>/dev/null | grep -E "quantize_rows_into::fast|bilinear_auto::fast|avx512_int16::blocked" | awk '{printf "%s %s  ", $1, $3}' | sed 's/colonav::depth::engine:://g')"
done; done
