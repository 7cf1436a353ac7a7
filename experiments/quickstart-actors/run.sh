#!/usr/bin/env bash
# Regenerates experiments/quickstart-actors/: the README's main job — PPO on C0
# with ground-truth depth through the actor runtime (configs/quickstart.toml,
# seed 1: 2 env actors × 8 envs, iceoryx2) — then deterministic evaluation on
# C0, C1, C2. The learning curve does not depend on timing or actor layout.
# Usage: bash experiments/quickstart-actors/run.sh   (from the repository root)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=experiments/quickstart-actors
bash scripts/setup.sh
cargo build --release --locked -p colonav-actors
bin=target/release/colonav
rm -rf runs/quickstart-actors-exp
/usr/bin/time -f "%e s wall" -o "$out/train_wall.txt" \
  "$bin" train configs/quickstart.toml --quiet --out runs/quickstart-actors-exp 2> "$out/train.log"
cp runs/quickstart-actors-exp/metrics.csv runs/quickstart-actors-exp/run.json "$out/"
for m in c0 c1 c2; do
  "$bin" eval runs/quickstart-actors-exp --model "$m" --episodes 20 --seed 1000 > "$out/eval_$m.txt"
done
