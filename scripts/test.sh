#!/usr/bin/env bash
# The whole test suite, from a clean checkout: installs what the tests need,
# then runs every test of the workspace (dependencies are optimised even in
# the test profile, see Cargo.toml) and the Python package's tests
# (scripts/test-python.sh: a venv with gymnasium, Stable-Baselines3 and torch
# from PyPI, the extension built by maturin). Extra arguments go to cargo test.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The extension module (python/) links against the interpreter only when
# loaded: it is built and tested by maturin and pytest below, not as a Rust test.
cargo test --workspace --exclude colonav-python --locked "$@"
bash scripts/test-python.sh
