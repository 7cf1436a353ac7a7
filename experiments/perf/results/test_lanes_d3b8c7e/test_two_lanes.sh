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
# compiled. So the suite tests the very binary the main job runs. The
# preconditions of unsafe code (the depth engine's SIMD kernels) are
# `assert!`s, checked in every build; plain `cargo test` (the dev profile)
# adds the remaining debug assertions and overflow checks.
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
# Four test threads per test binary (libtest's default is one per core): the
# runtime's integration tests mostly wait — on child processes, sockets and
# timeouts — and kept two cores 58 % busy with two threads (136 CPU-s in
# 118 s); with four they take 88 s instead of 118. Set RUST_TEST_THREADS to
# override.
export RUST_TEST_THREADS="${RUST_TEST_THREADS:-4}"
if [ $# -gt 0 ]; then
  # Arguments (cargo options, `-- <test filter>`): plain `cargo test`.
  cargo test --workspace --locked --profile bench "$@"
  exit
fi
# Without arguments the test binaries run concurrently (cargo test runs them
# one after another, 221 s here): the runtime's integration tests — mostly
# waiting on child processes, sockets and timeouts — beside the others, which
# run one after another. Each binary runs as cargo would run it (its
# package's directory as the working directory), its output kept in a log
# that is printed in full, in cargo's order, when all are done.
cargo test --workspace --locked --profile bench --no-run --message-format=json-render-diagnostics > "$target/test-binaries.json"
python3 scripts/run_test_binaries.py "$target/test-binaries.json" "$target/test-logs"
# Doc tests (none yet; rustdoc compiles them, so they run after the build).
cargo test --workspace --locked --profile bench --doc
