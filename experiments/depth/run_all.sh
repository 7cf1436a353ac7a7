#!/usr/bin/env bash
# Reproduces experiments/depth/results: synthetic data, the foundation, the C0
# adaptation variants, and their evaluation on held-out C0, C1 and C2.
#   experiments/depth/run_all.sh [path/to/colonav]   (default: target/release/colonav)
# Every run resumes from its checkpoint if interrupted.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
BIN="${1:-target/release/colonav}"
OUT=experiments/depth/results
mkdir -p "$OUT" data/depth

gen() { # name args...
  local name=$1; shift
  [ -f "data/depth/$name/manifest.jsonl" ] && [ "$(wc -l < "data/depth/$name/manifest.jsonl")" -gt 0 ] && return
  "$BIN" datagen "$@" --out "data/depth/$name" --jobs 2
}
gen foundation_proc --config configs/colon_procedural.toml --count 1200 --seed 11
gen c0_train --model c0 --count 1000 --seed 21
gen c0_val   --model c0 --count 200  --seed 22
gen c1_test  --model c1 --count 200  --seed 31
gen c2_test  --model c2 --count 200  --seed 41

SETS=(--data data/depth/c0_val --data data/depth/c1_test --data data/depth/c2_test)
params() { # key config: records "trainable of total" printed by depth-train
  "$BIN" depth-train --config "$2" --quiet | tee "$OUT/$1.train.txt"
}
params base_zero_shot configs/depth_foundation.toml
"$BIN" depth-eval --weights runs/depth/depth_foundation/last.safetensors "${SETS[@]}" --json "$OUT/base_zero_shot.json"
for v in depthcolnet full adapter_only cdeb_only head_only; do
  params "c0_$v" "configs/depth_c0_$v.toml"
  "$BIN" depth-eval --weights "runs/depth/depth_c0_$v/last.safetensors" "${SETS[@]}" --json "$OUT/c0_$v.json"
done
# Speed candidate: the same foundation with a narrower DPT.
params base_zero_shot_slim configs/depth_foundation_slim.toml
"$BIN" depth-eval --weights runs/depth/depth_foundation_slim/last.safetensors "${SETS[@]}" --json "$OUT/base_zero_shot_slim.json"
python3 - "$OUT" <<'PY'
import json, os, re, sys
out = sys.argv[1]
params = {}
for f in sorted(os.listdir(out)):
    if f.endswith(".train.txt"):
        m = re.search(r"(\d+) of (\d+) parameters trainable", open(os.path.join(out, f)).read())
        if m:
            params[f[:-len(".train.txt")]] = f"{int(m.group(1)):,} / {int(m.group(2)):,}"
json.dump(params, open(os.path.join(out, "params.json"), "w"), indent=1)
PY
python3 experiments/depth/make_tables.py "$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
