#!/usr/bin/env bash
# The whole test suite, from a clean checkout: installs what the tests need,
# then runs every test of the workspace. This includes the Python package's
# tests: the integration test `python` (python/tests/python.rs) runs pytest on
# the extension module built by this same invocation, in a venv with
# gymnasium, Stable-Baselines3 and torch from PyPI (scripts/python-venv.sh).
#
# One build serves both README commands: the tests run in cargo's `bench`
# profile, which inherits `release` and shares its directory, so every
# dependency `scripts/quickstart.sh` compiled (`cargo run --release`) is
# reused and only our two crates are compiled again — with debug assertions
# and overflow checks on, for the tests. They are set here rather than in
# Cargo.toml so that `cargo bench` keeps measuring release code.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
checks=()
for pkg in colonav '"colonav-actors"' '"colonav-python"'; do
    checks+=(--config "profile.bench.package.$pkg.debug-assertions=true" --config "profile.bench.package.$pkg.overflow-checks=true")
done
cargo test --workspace --locked --profile bench "${checks[@]}" "$@"
