#!/bin/bash
# Issue 12's three end-to-end figures on a new 2-core VM (fresh machine, 2026-12-24), one invocation,
# release build of 5e41a5c (/work/bin/colonav-5e41a5c), the background sweep SIGSTOPped
# (/work/bin/quiet_all): the README's main job 3x (ground truth), bench bare + t2 (ground truth),
# learned depth t2 with the fast model (int16, the paper preset's since 8dc8a82) and the navigation
# model (bf16), 3 interleaved rounds each, and DepthColNet maps/s of both models (batch 16, 2 threads).
set -u
BIN=/work/bin/colonav-5e41a5c
OUT=experiments/perf/results/newvm_5e41a5c
cd /work/main
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg); $(grep -m1 'model name' /proc/cpuinfo); avx512f: $(grep -c avx512f /proc/cpuinfo) cores"
for i in 1 2 3; do
  echo "=== train run $i $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 $BIN train configs/quickstart.toml --out /tmp/qsr/run$i 2>&1 | tail -1
  rm -rf /tmp/qsr/run$i
done
echo "=== bench bare,t2 ground truth, 3 rounds $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 $BIN bench configs/quickstart.toml --only bare,t2 --updates 20 --rounds 3 --json $OUT/gt.json 2>/dev/null | grep -E '^\| (bare|actors)'
echo "=== bench t2 learned: fast int16 then navigation bf16, 3 rounds each $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 $BIN bench configs/quickstart.toml --only t2 --updates 10 --rounds 3 \
  --depth-weights models/depth_c0_depthcolnet_fast.safetensors --depth-precision int16 --depth-head-size 56 \
  --json $OUT/learned_fast.json 2>/dev/null | grep -E '^\| actors'
RAYON_NUM_THREADS=2 $BIN bench configs/quickstart.toml --only t2 --updates 10 --rounds 3 \
  --depth-weights models/depth_c0_depthcolnet_nav.safetensors --depth-precision bf16 --depth-head-size 56 \
  --json $OUT/learned_nav.json 2>/dev/null | grep -E '^\| actors'
echo "=== bench-depth both models, batch 16, 2 threads, 3 rounds $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 $BIN bench-depth --threads 2 --batches 16 --models models/depth_c0_depthcolnet_fast.safetensors,models/depth_c0_depthcolnet_nav.safetensors \
  --impls bf16,int16 --head-size 56 --rounds 3 --json $OUT/depth.json 2>&1 | tail -12
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
