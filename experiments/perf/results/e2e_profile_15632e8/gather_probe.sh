#!/usr/bin/env bash
# The camera probe (6 bench poses, 64x64 full frames, AVX-512 level, 300 rounds) under perf, two
# lib test binaries alternating: libtest-dadca92 (`cargo test --profile bench -p colonav --lib
# --no-run` at dadca92) and libtest-shade1 (the same with gather_i32.patch applied); prints the
# samples in shade_avx512 and in raster::* and their ratio (the raster code is the same in both).
set -euo pipefail
for r in 1 2 3; do for b in dadca92 shade1; do
  CAMERA_PROBE_ROUNDS=300 CAMERA_PROBE_LEVEL=avx512 perf record -F 2999 -o /tmp/pp.$b.$r.data /work/bin/libtest-$b --ignored --exact sim::camera::tests::camera_probe --nocapture >/dev/null 2>&1
  perf report -i /tmp/pp.$b.$r.data --no-children --sort symbol -n 2>/dev/null | grep -E "^\s+[0-9.]+%" | awk -v b=$b -v r=$r '/shade_avx512/ {s+=$2} /raster::/ {ra+=$2} {t+=$2} END {printf "round %s %s shade %d raster %d total %d shade/raster %.3f\n", r, b, s, ra, t, s/ra}'
done; done
