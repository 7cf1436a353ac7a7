#!/usr/bin/env bash
# Regenerates experiments/scaling/: `colonav bench` on configs/quickstart.toml
# (64×64 camera, C0, horizon 32, 8 envs per env actor, 40 updates per variant).
# Run it on an otherwise idle machine: the numbers are wall-clock throughput.
# Usage: bash experiments/scaling/run.sh   (from the repository root)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=experiments/scaling
bash scripts/setup.sh
cargo build --release --locked -p colonav-actors
target/release/colonav bench configs/quickstart.toml --updates 40 --json "$out/bench.json" > "$out/bench.md"
git rev-parse --short=12 HEAD > "$out/commit.txt"
