#!/bin/bash
# The shading fetch change (04693e1) against its parent (764edc4): the lib test binaries' camera_probe
# (6 poses: C0 / C1 at 20 / 50 / 80 % of the centerline, 64x64, AVX-512; 1,000 rounds, each frame
# full and then depth-only, so their difference is the shading stage), alternating builds, ROUNDS rounds (default 6),
# pinned to CPU 1. The binaries: `cargo test --locked --profile bench -p colonav --lib --no-run` at
# each commit, copied to /work/bin/libtest-<commit>. Usage: bash run.sh > run.out
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
for r in $(seq 1 ${ROUNDS:-6}); do
  for c in 764edc4 04693e1; do
    echo "=== round $r $c load $(cut -d' ' -f1-3 /proc/loadavg)"
    CAMERA_PROBE_ROUNDS=1000 taskset -c 1 /work/bin/libtest-$c --ignored --exact sim::camera::tests::camera_probe --nocapture 2>&1 | grep -o 'probe Avx.*'
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
