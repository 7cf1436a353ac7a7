#!/bin/bash
# Camera bench of 6fcb9e6 on the idle VM: per-stage split and thread-CPU frames/s per core at 64x64.
# Binary: `cargo bench --locked -p colonav --bench camera --no-run` at 6fcb9e6 (target/release/deps/camera-*).
cd /work/main
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=1 /tmp/camera_head --bench --warm-up-time 1 --measurement-time 2 'camera_cpu/c./64x64' 2>&1 | grep -E "^renderer|^\||^camera_cpu|time:|thrpt:"
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
