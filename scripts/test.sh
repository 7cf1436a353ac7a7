#!/usr/bin/env bash
# The whole test suite, from a clean checkout: installs what the tests need,
# then runs every test of the workspace. This includes the Python package's
# tests: the integration test `python` (python/tests/python.rs) runs pytest on
# the extension module built by this same invocation, in a venv with
# gymnasium, Stable-Baselines3 and torch from PyPI (scripts/python-venv.sh).
#
# One build serves both README commands: the tests run in cargo's `bench`
# profile (what `cargo test --release` uses), which inherits `release` and
# shares its directory, so everything `scripts/quickstart.sh` compiled
# (`cargo run --release`: the dependencies, the `colonav` library and the
# `colonav` binary) is reused as it is and only the test targets are
# compiled. So the suite tests the very binary the main job runs. Plain
# `cargo test` (the dev profile) adds debug assertions and overflow checks.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The tests' Python venv (PyPI downloads) is made while cargo compiles; the
# tests that need it wait for it (scripts/python-venv.sh locks). Its output
# goes to target/py-venv.log; a failure shows again when a test asks for it.
target="${CARGO_TARGET_DIR:-$PWD/target}"
mkdir -p "$target"
bash scripts/python-venv.sh > /dev/null 2> "$target/py-venv.log" &
venv_pid=$!
trap 'kill $venv_pid 2> /dev/null || true' EXIT  # a failed build or Ctrl-C stops the pip install too
cargo test --workspace --locked --profile bench "$@"
