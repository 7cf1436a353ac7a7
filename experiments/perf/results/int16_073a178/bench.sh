#!/bin/bash
# int16 against f32 / bf16 on the AVX2 engine, one binary (release build of 073a178 = /work/bin/colonav-int16).
# Every speed measurement runs under /work/bin/quiet (the background paper_scale sweep paused, ≤ 300 s);
# other processes on the VM (another agent's builds and tests) were NOT paused: the load is printed beside each.
#   bash experiments/perf/results/int16_073a178/bench.sh > experiments/perf/results/int16_073a178/bench.md
cd "$(dirname "$0")/../../../.."
B=${B:-/work/bin/colonav-int16}
W=models/depth_c0_depthcolnet_nav.safetensors
echo "# $(date -u +%FT%TZ); $(grep -m1 'model name' /proc/cpuinfo); $(nproc) CPUs; flags: $(grep -o -m1 -w avx2 /proc/cpuinfo) $(grep -o -m1 -w fma /proc/cpuinfo) (avx512f on $(grep -c avx512f /proc/cpuinfo) CPUs); binary $B ($(md5sum < $B | cut -c1-12))"
run() { # command...: prints it, the load before and after, its output
  echo; echo "## \`$*\`"; echo "uptime before: $(uptime); runnable/total tasks: $(cut -d" " -f4 /proc/loadavg); busiest: $(ps -eo pcpu,comm --sort=-pcpu | sed -n 2,3p | tr -s " " | tr "\n" ";")"; echo '```'
  /work/bin/quiet "$@" 2>&1
  echo '```'; echo "uptime after: $(uptime)"
}
# Six bench-depth invocations, the order of the implementations alternating (this VM's
# throughput drifts by tens of percent within a minute: compare rows of one invocation).
for order in f32,bf16,int16 int16,bf16,f32 f32,bf16,int16 int16,bf16,f32 f32,bf16,int16 int16,bf16,f32; do
  run env RAYON_NUM_THREADS=2 $B bench-depth --threads 2 --models $W --impls $order --isas avx2 --batches 16 --head-size 56 --seconds 1.5 --repeats 3
done
# End to end, two rounds, alternating order.
for p in f32 bf16 int16 int16 bf16 f32; do
  run $B bench configs/quickstart.toml --only sync,t2 --updates 10 --depth-weights $W --depth-precision $p --depth-head-size 56
done
