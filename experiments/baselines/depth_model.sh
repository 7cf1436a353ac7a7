#!/usr/bin/env bash
# The DepthColNet weights the learned-depth navigation runs use
# (configs/baselines/ours_depthcolnet*.toml read
# runs/depth/depth_c0_depthcolnet_nav/last.safetensors): the data, seeds and
# foundation of experiments/depth/run_all.sh, then DepthColNet (adapters +
# CDEB + decoder) adapted on the C0 views plus 1,000 close, wall-facing C0
# views (configs/datagen_c0_wide.toml). Skips what already exists; each
# training resumes from its checkpoint if interrupted.
#   bash experiments/baselines/depth_model.sh [path/to/colonav]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
if [ $# -eq 0 ]; then cargo build --release -p colonav-actors --quiet; fi
BIN="${1:-target/release/colonav}"
mkdir -p data/depth

gen() { # name args...
  local name=$1; shift
  [ -f "data/depth/$name/manifest.jsonl" ] && [ "$(wc -l < "data/depth/$name/manifest.jsonl")" -gt 0 ] && return
  "$BIN" datagen "$@" --out "data/depth/$name" --jobs 2
}
gen foundation_proc --config configs/colon_procedural.toml --count 1200 --seed 11
gen c0_train --model c0 --count 1000 --seed 21
gen c0_val   --model c0 --count 200  --seed 22
gen c0_train_wide --config configs/datagen_c0_wide.toml --model c0 --count 1000 --seed 23
gen c0_val_wide   --config configs/datagen_c0_wide.toml --model c0 --count 200  --seed 24

# A finished training resumes at its last step and returns at once.
"$BIN" depth-train --config configs/depth_foundation.toml --quiet
"$BIN" depth-train --config configs/depth_c0_depthcolnet_nav.toml --quiet
# The default-view adaptation (experiments/depth), for experiments/learned_depth.toml.
"$BIN" depth-train --config configs/depth_c0_depthcolnet.toml --quiet
for w in depth_c0_depthcolnet_nav depth_c0_depthcolnet; do
  "$BIN" depth-eval --weights "runs/depth/$w/last.safetensors" --data data/depth/c0_val --data data/depth/c0_val_wide
done
