#!/bin/bash
# Accuracy on the held-out views (as experiments/perf/results/int16_073a178/accuracy.sh:
# C0 seeds 22 / 24 default / close wall-facing = the nav_c0_val / nav_c0_val_wide sets,
# C1 seeds 32 / 34) of the committed navigation model and the trained candidates, in the
# rollout engine's settings: int16 and bf16, head 56 / 48 / 40.
# PRECS="int16" / HEADS="56 42" choose other precisions / head sizes.
#   B=path/to/colonav bash experiments/perf/nav_cheap/accuracy.sh OUT_DIR name=weights ...
cd "$(dirname "$0")/../../.."
B=${B:?set B to the colonav binary}
OUT=${1:?output directory}; shift
[ -f data/depth/nav_c0_val/manifest.jsonl ] || $B datagen --model c0 --count 200 --seed 22 --out data/depth/nav_c0_val --jobs 2
[ -f data/depth/nav_c0_val_wide/manifest.jsonl ] || $B datagen --config configs/datagen_c0_wide.toml --model c0 --count 200 --seed 24 --out data/depth/nav_c0_val_wide --jobs 2
[ -f data/depth/c1_val/manifest.jsonl ] || $B datagen --model c1 --count 200 --seed 32 --out data/depth/c1_val --jobs 2
[ -f data/depth/c1_val_wide/manifest.jsonl ] || $B datagen --config configs/datagen_c0_wide.toml --model c1 --count 200 --seed 34 --out data/depth/c1_val_wide --jobs 2
mkdir -p "$OUT"
SETS="--data data/depth/nav_c0_val --data data/depth/nav_c0_val_wide --data data/depth/c1_val --data data/depth/c1_val_wide"
for nw in "$@"; do
  n=${nw%%=*}; w=${nw#*=}
  for e in ${PRECS:-int16 bf16}; do
    for hs in ${HEADS:-56 48 40}; do
      echo "$B depth-eval --weights $w $SETS --engine $e --head-size $hs --json $OUT/${n}_${e}_head${hs}.json" > "$OUT/${n}_${e}_head${hs}.txt"
      $B depth-eval --weights "$w" $SETS --engine $e --head-size $hs --json "$OUT/${n}_${e}_head${hs}.json" >> "$OUT/${n}_${e}_head${hs}.txt"
    done
  done
done
