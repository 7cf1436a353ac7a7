#!/bin/bash
# Camera bench on session 19's Zen 5 VM (AVX-512): per-stage split and frames/s at 64x64, one thread.
# Binary: `cargo bench --locked -p colonav --bench camera --no-run` at 7224907 (target/release/deps/camera-*),
# copied to /tmp/camera_head; the camera code is unchanged since ae7f04e.
cd /work/main
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=1 /tmp/camera_head --bench --warm-up-time 1 --measurement-time 2 'camera_cpu/c./64x64' 2>&1 | grep -E "^renderer|^\||^camera_cpu|time:|thrpt:"
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
