#!/bin/bash
# Back-to-back: the AVX2 engine before (76a3754) and after (3437a00) the vectorised epilogue.
cd /work/main
out=experiments/perf/results/epilogue_3437a00
P=$(pgrep -f "sweep experiments/paper_scale")
kill -STOP $P; sleep 3
{
echo "# $(date -u +%FT%TZ); $(grep -m1 'model name' /proc/cpuinfo); flags: $(grep -o -m1 -w 'avx2' /proc/cpuinfo) $(grep -o -m1 -w 'fma' /proc/cpuinfo) (no avx512f: $(grep -c avx512f /proc/cpuinfo) CPUs have it); the two colonav sweeps on the machine SIGSTOPped during the runs"
echo "# load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
for c in 76a3754 3437a00; do
  echo "## /work/bin/colonav-$c (release build of $c)"
  echo "# RAYON_NUM_THREADS=2 /work/bin/colonav-$c bench-depth --threads 2 --models models/depth_c0_depthcolnet_nav.safetensors --impls f32,bf16 --isas avx2 --batches 8,16,32 --head-size 56 --seconds 1.5 --repeats 3"
  RAYON_NUM_THREADS=2 /work/bin/colonav-$c bench-depth --threads 2 --models models/depth_c0_depthcolnet_nav.safetensors --impls f32,bf16 --isas avx2 --batches 8,16,32 --head-size 56 --seconds 1.5 --repeats 3 2>&1
done
for c in 76a3754 3437a00; do
  echo "## /work/bin/colonav-$c bench configs/quickstart.toml --only sync,t2 --updates 10 --depth-weights models/depth_c0_depthcolnet_nav.safetensors --depth-precision bf16 --depth-head-size 56"
  /work/bin/colonav-$c bench configs/quickstart.toml --only sync,t2 --updates 10 --depth-weights models/depth_c0_depthcolnet_nav.safetensors --depth-precision bf16 --depth-head-size 56 2>&1 | grep -E "^\| (variant|---|synchronous|actors)|^load|^camera"
done
echo "# load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
} > $out/bench.md
kill -CONT $P
