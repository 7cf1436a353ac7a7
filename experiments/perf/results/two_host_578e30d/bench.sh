#!/usr/bin/env bash
# Two-host throughput (issue 18, item 5): the t2 layout (2 env actor threads, 16 envs) on one
# host over iceoryx2, then the same envs split over a rollout host on 127.0.0.1 over Zenoh,
# back to back in one invocation; twice, with the load printed beside each.
#   COLONAV_BIN=/path/to/colonav bash experiments/perf/results/two_host_578e30d/bench.sh > bench.md
set -euo pipefail
cd "$(dirname "$0")/../../../.."
B="${COLONAV_BIN:-target/release/colonav}"
echo "# $(date -u +%FT%TZ); $(grep -m1 'model name' /proc/cpuinfo); $(nproc) CPUs; binary $B"
for run in 1 2; do
  echo "## run $run: RAYON_NUM_THREADS=2 $B bench configs/quickstart.toml --only h2 --updates 20"
  echo "uptime before: $(uptime)"
  RAYON_NUM_THREADS=2 "$B" bench configs/quickstart.toml --only h2 --updates 20
  echo "uptime after: $(uptime)"
done
