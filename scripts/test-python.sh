#!/usr/bin/env bash
# The Python package's tests (python/tests, pytest): builds the extension
# into the venv of scripts/python-venv.sh with maturin (dev profile: reuses
# the workspace test build's dependencies) and runs pytest with the
# `colonav` CLI of the same build, whose error messages the tests compare.
# Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-$PWD/target}"
venv=$(bash scripts/python-venv.sh)
cargo build --locked -p colonav-actors --bin colonav
start=$(date +%s)
VIRTUAL_ENV="$venv" PATH="$venv/bin:$PATH" maturin develop --locked --quiet -m python/Cargo.toml
echo "test-python: extension built in $(( $(date +%s) - start )) s" >&2
COLONAV_CLI="$target/debug/colonav" RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-2}" \
    "$venv/bin/python" -m pytest python/tests -q -p no:cacheprovider "$@"
