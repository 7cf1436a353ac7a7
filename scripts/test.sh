#!/usr/bin/env bash
# The whole test suite, from a clean checkout: installs what the tests need,
# then runs every test of the workspace (dependencies are optimised even in
# the test profile, see Cargo.toml). This includes the Python package's tests:
# the integration test `python` (python/tests/python.rs) runs pytest on the
# extension module built by this same invocation, in a venv with gymnasium,
# Stable-Baselines3 and torch from PyPI (scripts/python-venv.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --workspace --locked "$@"
