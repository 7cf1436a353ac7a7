#!/bin/bash
# Accuracy of the engine per precision on the held-out views (made as experiments/perf/depth_accuracy.sh makes them).
#   bash experiments/perf/results/int16_073a178/accuracy.sh
cd "$(dirname "$0")/../../../.."
B=${B:-/work/bin/colonav-int16}
OUT=experiments/perf/results/int16_073a178/accuracy
W=models/depth_c0_depthcolnet_nav.safetensors
[ -f data/depth/c0_val/manifest.jsonl ] || $B datagen --model c0 --count 200 --seed 22 --out data/depth/c0_val --jobs 2
[ -f data/depth/c0_val_wide/manifest.jsonl ] || $B datagen --config configs/datagen_c0_wide.toml --model c0 --count 200 --seed 24 --out data/depth/c0_val_wide --jobs 2
[ -f data/depth/c1_val/manifest.jsonl ] || $B datagen --model c1 --count 200 --seed 32 --out data/depth/c1_val --jobs 2
[ -f data/depth/c1_val_wide/manifest.jsonl ] || $B datagen --config configs/datagen_c0_wide.toml --model c1 --count 200 --seed 34 --out data/depth/c1_val_wide --jobs 2
mkdir -p $OUT
SETS="--data data/depth/c0_val --data data/depth/c0_val_wide --data data/depth/c1_val --data data/depth/c1_val_wide"
for e in f32 bf16 int16; do
  for hs in 56 70; do
    $B depth-eval --weights $W $SETS --engine $e --head-size $hs --json $OUT/${e}_head${hs}.json > $OUT/${e}_head${hs}.txt
  done
done
python3 - "$OUT" <<'PY'
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
res = {}
for f in sorted(out.glob("*.json")):
    d = json.loads(f.read_text())
    for r in d["results"]:
        res[(f.stem, pathlib.Path(r["set"]).name)] = (r["metrics"], r["target"])
lines = ["| forward pass | set | Abs.Rel | δ1 | target error | target p90 | gate agreement | Abs.Rel − f32 | target error − f32 |", "|---|---|---|---|---|---|---|---|---|"]
for hs in (56, 70):
    for e in ("f32", "bf16", "int16"):
        for s in ("c0_val", "c0_val_wide", "c1_val", "c1_val_wide"):
            m, t = res[(f"{e}_head{hs}", s)]
            m0, t0 = res[(f"f32_head{hs}", s)]
            lines.append(f"| {e}, head {hs} | {s} | {m['abs_rel']:.4f} | {m['delta1']:.4f} | {t['mean_error']:.4f} | {t['p90_error']:.4f} | {t['gate_agreement']:.3f} | {m['abs_rel'] - m0['abs_rel']:+.4f} | {t['mean_error'] - t0['mean_error']:+.4f} |")
(out / "table.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
