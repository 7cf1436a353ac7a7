#!/usr/bin/env bash
# The main job on a fresh machine: installs what the build needs, then trains
# the navigation policy on the small default config with the actor runtime.
# Extra arguments go to `colonav train` (e.g. --out DIR, --deterministic).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo run --release --locked -p colonav-actors -- train configs/quickstart.toml "$@"
