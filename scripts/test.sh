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
# Arguments: cargo's before `--` (e.g. `-p colonav`), the test binaries' after
# it (e.g. a test name filter), as with `cargo test`.
cargo_args=(); test_args=(); after=0
for arg in "$@"; do
  if [ "$after" = 0 ] && [ "$arg" = "--" ]; then after=1
  elif [ "$after" = 0 ]; then cargo_args+=("$arg")
  else test_args+=("$arg"); fi
done
# A whole-workspace run builds the `colonav` CLI, so the Python tests must find it
# (python/tests/python.rs fails instead of letting pytest skip the tests that
# compare the package's error messages with the CLI's).
if [ ${#cargo_args[@]} -eq 0 ]; then export COLONAV_REQUIRE_CLI=1; fi
# cargo builds the test binaries and scripts/run_tests.py runs each as soon as
# it is built, all concurrently (`cargo test` would run them one by one after
# the last build). Where the cores would otherwise idle — the runtime's
# integration tests mostly wait — the other binaries fill them: with nothing
# to compile the suite runs in 126-142 s instead of 165-169 s; cold, with the
# compiler busy, there is little idle CPU to fill
# (experiments/perf/results/test_concurrency_4dc72c7/, build_time_4f46f05/).
# Integration tests run the `colonav` binary, which cargo may link after them
# (cold, it is the last artifact): run_tests.py holds them until it is built.
# The compiler runs at a lower priority, so the tests, whose timeouts assume a
# share of the cores, come first. Every binary's output:
# target/test-logs/<binary>.log, printed whole as it ends.
logs="$target/test-logs"
rm -rf "$logs"
{
  status=0
  nice -n 5 cargo test --workspace --locked --profile bench --no-run \
    --message-format=json-render-diagnostics "${cargo_args[@]}" || status=$?
  echo "{\"reason\": \"cargo-exit\", \"status\": $status}"
} | python3 scripts/run_tests.py --logs "$logs" -- "${test_args[@]}"
