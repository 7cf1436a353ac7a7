#!/usr/bin/env bash
# experiments/python: SB3 PPO on colonav.sb3.VecEnv against `colonav train --deterministic`
# (the synchronous trainer: one process stepping and learning in turn, as SB3 does)
# on the same config (config.toml: C0, ground-truth depth, 204,800 env
# steps), seeds 1 2 3, each evaluated by the paper's metrics on the same 20
# episode starts of C0 and C1 (`colonav eval --seed 1000`); then the raw
# step throughput of make_vec(...).step from Python against the Rust loop.
# Two threads on each side (RAYON_NUM_THREADS=2, torch 2 threads). Run
# directories go to $CARGO_TARGET_DIR/python-exp; the raw outputs kept are
# copied to results/, the tables to results.md (make_tables.py).
set -euo pipefail
cd "$(dirname "$0")/../.."
export RAYON_NUM_THREADS=2
here=experiments/python
target="${CARGO_TARGET_DIR:-$PWD/target}"
runs="$target/python-exp"
venv=$(bash scripts/python-venv.sh)
py="$venv/bin/python"
# The CLI and the extension module in one release build; the package staged for PYTHONPATH.
cargo build --release --locked -p colonav-actors -p colonav-python
export PYTHONPATH="$(bash scripts/python-stage.sh "$target/release")"
cli="$target/release/colonav"
seeds="${SEEDS:-1 2 3}"
mkdir -p "$runs" "$here/results"
git rev-parse --short=12 HEAD > "$here/results/commit.txt"
: > "$here/results/load.txt"
now() { date +%s.%N; }
for s in $seeds; do
    while [ -e /work/BENCH.lock ]; do sleep 30; done
    echo "seed $s: $(uptime)" >> "$here/results/load.txt"
    d="$runs/colonav-$s"; rm -rf "$d"
    t0=$(now)
    "$cli" train "$here/config.toml" --deterministic --seed "$s" --out "$d" --quiet > "$d.log" 2>&1
    t1=$(now)
    echo "{\"method\": \"colonav_train\", \"seed\": $s, \"process_wall_s\": $(awk "BEGIN{print $t1 - $t0}")}" > "$d/wall.json"
    for m in c0 c1; do "$cli" eval "$d" --model "$m" --episodes 20 --seed 1000 --out "$d/eval_$m.jsonl" > "$d/eval_$m.txt"; done
    d="$runs/sb3-$s"; rm -rf "$d"
    t0=$(now)
    "$py" "$here/sb3_ppo.py" --config "$here/config.toml" --seed "$s" --out "$d" --threads 2 > "$d.log" 2>&1
    t1=$(now)
    echo "{\"method\": \"sb3_ppo\", \"seed\": $s, \"process_wall_s\": $(awk "BEGIN{print $t1 - $t0}")}" > "$d/wall.json"
done
for s in $seeds; do
    for m in colonav sb3; do
        src="$runs/$m-$s"; dst="$here/results/$m-$s"; mkdir -p "$dst"
        cp "$src.log" "$dst/train.log"
        for f in metrics.csv wall.json train.json eval_c0.jsonl eval_c1.jsonl eval_c0.txt eval_c1.txt run.json; do
            [ -e "$src/$f" ] && cp "$src/$f" "$dst/"
        done
    done
done
while [ -e /work/BENCH.lock ]; do sleep 30; done
uptime > "$here/results/bench_load.txt"
"$py" "$here/bench_step.py" --config "$here/config.toml" --envs 1,4,16 --steps 400 --reps 5 --threads 2 --sb3 --out "$here/results/bench.json"
uptime >> "$here/results/bench_load.txt"
"$py" "$here/make_tables.py" "$here/results" > "$here/results.md"
cat "$here/results.md"
