#!/usr/bin/env bash
# The paper's Table IV comparison in a regime where it can show (issue 13):
# the broad foundation (configs/depth_foundation_broad.toml: 12 blocks, 20,000
# views of 40 foundation-family colons), then six rows adapted on C0 at two
# data sizes (1,000 and 200 views) with 3 training seeds each, evaluated on
# held-out C0, C1, C2 and a foreign texture family (`datagen --family foreign`),
# default and wall-facing views: Abs.Rel, delta1, target error, gate agreement.
# Skips what exists; every training resumes.  --jobs J trainings at a time.
#   bash experiments/depth_paper/run.sh [--jobs 2] [--committed-foundation] [--out DIR]
#   COLONAV_BIN=/path/to/colonav bash experiments/depth_paper/run.sh --jobs 2
# --committed-foundation: adapt the foundation committed in models/
# (scripts/install_models.sh, checked against models/SHA256SUMS) instead of
# pretraining one (skips the 20,000 foundation views and the ~45 min
# training); its checksum goes to DIR/foundation.txt.
# --out DIR: results there (default experiments/depth_paper/results).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
JOBS=1
COMMITTED=0
OUT=experiments/depth_paper/results
while [ $# -gt 0 ]; do
  case "$1" in
    --jobs) JOBS="$2"; shift 2 ;;
    --committed-foundation) COMMITTED=1; shift ;;
    --out) OUT="$2"; shift 2 ;;
    *) echo "run.sh: unknown argument $1 (--jobs J, --committed-foundation, --out DIR)" >&2; exit 2 ;;
  esac
done
# COLONAV_BIN=path: run every step with that binary (one build for the
# whole table, whatever is rebuilt meanwhile); else build and use the release binary.
if [ -n "${COLONAV_BIN:-}" ]; then
  BIN="$COLONAV_BIN"
else
  cargo build --release -p colonav-actors --locked --quiet
  BIN=target/release/colonav
fi
gen() { # name args...
  local name=$1; shift
  [ -f "data/depth/$name/manifest.jsonl" ] && [ "$(wc -l < "data/depth/$name/manifest.jsonl")" -gt 0 ] && return
  "$BIN" datagen "$@" --out "data/depth/$name" --jobs 2
}
gen c0_train --model c0 --count 1000 --seed 21
gen c0_train_small --model c0 --count 200 --seed 21   # the first 200 views of c0_train's stream
gen c0_val --model c0 --count 200 --seed 22
gen c0_val_wide --config configs/datagen_c0_wide.toml --model c0 --count 200 --seed 24
gen c1_val --model c1 --count 200 --seed 32
gen c1_val_wide --config configs/datagen_c0_wide.toml --model c1 --count 200 --seed 34
gen c2_val --model c2 --count 200 --seed 42
if [ $COMMITTED -eq 0 ] && ! { [ -f data/depth/foundation_broad/family.json ] && [ -d data/depth/foundation_broad/colon-039 ]; }; then
  "$BIN" datagen --config configs/datagen_foundation.toml --family foundation --colons 40 --count 20000 --seed 101 --jobs 2 --out data/depth/foundation_broad
fi
[ -d data/depth/foreign_val/colon-009 ] || \
  "$BIN" datagen --family foreign --colons 10 --count 200 --seed 202 --jobs 2 --out data/depth/foreign_val

mkdir -p "$OUT"
if [ $COMMITTED -eq 1 ]; then
  bash scripts/install_models.sh > /dev/null
  sum=$(sha256sum < runs/depth/depth_foundation_broad/last.safetensors | cut -d' ' -f1)
  grep -q "^$sum  depth_foundation_broad.safetensors$" models/SHA256SUMS || { echo "run.sh: runs/depth/depth_foundation_broad/last.safetensors is not the committed foundation" >&2; exit 1; }
  echo "foundation: models/depth_foundation_broad.safetensors (committed), sha256 $sum" > "$OUT/foundation.txt"
# Each (re)started foundation training appends its wall time; a finished one
# (its curve already copied) is not started again, so a resume records nothing.
elif [ ! -f "$OUT/foundation_log.csv" ]; then
  { echo "# $(date -u +%FT%TZ) depth-train --config configs/depth_foundation_broad.toml"
    { time "$BIN" depth-train --config configs/depth_foundation_broad.toml --quiet; } 2>&1; } >> "$OUT/foundation_time.txt"
  cp runs/depth/depth_foundation_broad/log.csv "$OUT/foundation_log.csv"
fi
SETS=(--data data/depth/c0_val --data data/depth/c0_val_wide --data data/depth/c1_val --data data/depth/c1_val_wide --data data/depth/c2_val --data data/depth/foreign_val)
[ -f "$OUT/base_zero_shot.json" ] || "$BIN" depth-eval --weights runs/depth/depth_foundation_broad/last.safetensors "${SETS[@]}" --json "$OUT/base_zero_shot.json" > /dev/null

CFG=runs/depth_paper/configs
python3 experiments/depth_paper/make_configs.py "$CFG" "$ROOT" > /dev/null
one() { # config
  local name; name=$(basename "$1" .toml)
  [ -f "$OUT/$name.json" ] && return 0
  "$BIN" depth-train --config "$1" --quiet > "$OUT/$name.train.txt"
  "$BIN" depth-eval --weights "runs/depth_paper/$name/last.safetensors" "${SETS[@]}" --json "$OUT/$name.json" > /dev/null
}
export -f one; export BIN OUT SETS_STR="${SETS[*]}"
# The paper's comparison first (DepthColNet against full fine-tuning), so an
# interrupted run has the rows that matter most; then the other rows.
for row in depthcolnet full decoder_only adapter_only cdeb_only ours_extensions_decoder; do
  for seed in 0 1 2; do for size in full small; do echo "$CFG/${row}_${size}_s$seed.toml"; done; done
done | xargs -P "$JOBS" -I{} bash -c 'SETS=($SETS_STR); one "$@"' _ {}
python3 experiments/depth_paper/make_table.py "$OUT" > "$OUT/table.md"
cat "$OUT/table.md"
