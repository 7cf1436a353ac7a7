#!/usr/bin/env bash
# Accuracy of the navigation depth model per forward pass: the burn reference,
# and the inference engine in f32 and bf16 at head sizes 70 (the model's input
# side, Depth Anything's DPT), 56, 40 and 32 — Abs.Rel, δ1 and the
# navigation-target agreement (target error / half-diagonal, p90, gate
# agreement) on held-out C0 and C1 views, default and close wall-facing.
#   bash experiments/perf/depth_accuracy.sh [WEIGHTS] [OUT_DIR]
# WEIGHTS defaults to the navigation model of experiments/baselines/depth_model.sh.
# Makes the held-out C1 sets (seeds 32, 34) when missing.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
W="${1:-runs/depth/depth_c0_depthcolnet_nav/last.safetensors}"
OUT="${2:-experiments/perf/accuracy}"
BIN="${COLONAV_BIN:-target/release/colonav}"
[ -x "$BIN" ] || cargo build --release -p colonav-actors --locked --quiet
[ -f data/depth/c1_val/manifest.jsonl ] || "$BIN" datagen --model c1 --count 200 --seed 32 --out data/depth/c1_val --jobs 2
[ -f data/depth/c1_val_wide/manifest.jsonl ] || "$BIN" datagen --config configs/datagen_c0_wide.toml --model c1 --count 200 --seed 34 --out data/depth/c1_val_wide --jobs 2
mkdir -p "$OUT"
SETS=(--data data/depth/c0_val --data data/depth/c0_val_wide --data data/depth/c1_val --data data/depth/c1_val_wide)
"$BIN" depth-eval --weights "$W" "${SETS[@]}" --engine reference --json "$OUT/reference.json"
for e in f32 bf16; do
  for hs in 70 56 40 32; do
    "$BIN" depth-eval --weights "$W" "${SETS[@]}" --engine "$e" --head-size "$hs" --json "$OUT/${e}_head${hs}.json"
  done
done
python3 - "$OUT" <<'PY'
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
rows = []
for f in sorted(out.glob("*.json")):
    d = json.loads(f.read_text())
    name = d.get("engine", "reference") + ("" if d.get("head_size") is None else f", head {d['head_size']}")
    for r in d["results"]:
        s = pathlib.Path(r["set"]).name
        m, t = r["metrics"], r["target"]
        rows.append((name, s, m["abs_rel"], m["delta1"], t["mean_error"], t["p90_error"], t["gate_agreement"]))
lines = ["| forward pass | set | Abs.Rel | δ1 | target error | target p90 | gate agreement |", "|---|---|---|---|---|---|---|"]
for r in rows:
    lines.append(f"| {r[0]} | {r[1]} | {r[2]:.4f} | {r[3]:.4f} | {r[4]:.4f} | {r[5]:.4f} | {r[6]:.3f} |")
(out / "table.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
