#!/bin/bash
# Engine speed of candidate navigation-model shapes (issue 12), random weights (the
# engine's speed depends on the shape only) and the committed navigation model, int16
# and bf16, head 56 / 48 / 40, batch 16, 2 threads: one bench-depth invocation, under
# /work/bin/quiet (the background sweep paused ≤ 300 s; other processes are not), with
# the load printed beside it. The rows run in ROUNDS rounds (all shapes in turn each
# round), so load that comes and goes hits every shape alike; the summary is per row.
# JSON=path also writes the rows as JSON. PAUSE="pid ..." also SIGSTOPs those processes (your own, e.g. a depth-train) meanwhile.
#   B=path/to/colonav bash experiments/perf/nav_cheap/bench_shapes.sh [shape.toml|weights ...] > out.md
cd "$(dirname "$0")/../../.."
B=${B:?set B to the colonav binary}
S=experiments/perf/nav_cheap/shapes
if [ $# -gt 0 ]; then MODELS=$(IFS=,; echo "$*"); else
  MODELS=models/depth_c0_depthcolnet_nav.safetensors,$S/f24.toml,$S/f16.toml,$S/f16_d9.toml,$S/nav_in56.toml,$S/f24_in56.toml,$S/f16_in56.toml,$S/f16_d9_in56.toml
fi
IMPLS=${IMPLS:-int16,bf16}
HEADS=${HEADS:-56,48,40}
SECONDS_PER=${SECONDS_PER:-0.5}
REPEATS=${REPEATS:-1}
ROUNDS=${ROUNDS:-5}
echo "# $(date -u +%FT%TZ); $(grep -m1 'model name' /proc/cpuinfo); $(nproc) CPUs; binary $B ($(md5sum < $B | cut -c1-12))"
echo; echo "uptime before: $(uptime); runnable/total tasks: $(cut -d' ' -f4 /proc/loadavg); busiest: $(ps -eo pcpu,comm --sort=-pcpu | sed -n 2,4p | tr -s ' ' | tr '\n' ';')"
CMD=(env RAYON_NUM_THREADS=2 $B bench-depth --threads 2 --models $MODELS --impls $IMPLS --isas avx2 --batches 16 --head-size $HEADS --seconds $SECONDS_PER --repeats $REPEATS --rounds $ROUNDS ${JSON:+--json $JSON})
echo; echo "\`/work/bin/quiet ${CMD[*]}\`"; echo '```'
[ -n "${PAUSE:-}" ] && kill -STOP $PAUSE
/work/bin/quiet "${CMD[@]}" 2>&1
[ -n "${PAUSE:-}" ] && kill -CONT $PAUSE
echo '```'; echo "uptime after: $(uptime); busiest: $(ps -eo pcpu,comm --sort=-pcpu | sed -n 2,4p | tr -s ' ' | tr '\n' ';')"
