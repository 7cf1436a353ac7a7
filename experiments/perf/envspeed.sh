#!/usr/bin/env bash
# Env-step and camera speed (issue 12, items 3 and the camera goal): the
# renderer per stage and per SIMD level, the env step per stage (contacts,
# camera), and `colonav bench` (bare loop split, 1 and 2 env actors as threads,
# ground-truth depth, quickstart config). Prints `uptime` beside every block;
# figures measured under load are provisional.
#
#   bash experiments/perf/envspeed.sh [OUT_DIR]   (default experiments/perf/envspeed-raw)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-experiments/perf/envspeed-raw}
mkdir -p "$out"
commit=$(git rev-parse --short=12 HEAD)
stamp() { echo "commit $commit; $(uptime)"; }
{
  stamp
  RAYON_NUM_THREADS=1 cargo bench -p colonav --bench camera --locked -- camera_cpu camera_levels 2>&1
  stamp
} | tee "$out/camera.txt"
{
  stamp
  RAYON_NUM_THREADS=1 cargo bench -p colonav --bench env --locked 2>&1
  stamp
} | tee "$out/env.txt"
cargo build --release -p colonav-actors --locked
{
  stamp
  RAYON_NUM_THREADS=2 cargo run --release -q -p colonav-actors --locked -- bench configs/quickstart.toml --only bare,t1,t2 --updates 40 --json "$out/bench.json" 2>&1
  stamp
} | tee "$out/bench.txt"
