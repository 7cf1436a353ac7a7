#!/usr/bin/env bash
# The whole test suite, from a clean checkout: installs what the tests need,
# then runs every test of the workspace (dependencies are optimised even in
# the test profile, see Cargo.toml).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --workspace --locked "$@"
