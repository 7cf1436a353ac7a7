#!/usr/bin/env bash
# The Python package's tests alone (python/tests, pytest), with pytest's
# output shown: the workspace test build in the `bench` profile, as
# scripts/test.sh (it reuses the main job's release build and builds the
# extension module `colonav._colonav` and the `colonav` CLI in one feature
# resolution), then
# only the integration test `python` of package colonav-python, which stages
# the package, makes the venv of scripts/python-venv.sh and runs pytest.
# Extra arguments go to pytest (e.g. -k trajectory).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --workspace --locked --profile bench --no-run
PYTEST_ADDOPTS="${*:-}" cargo test --workspace --locked --profile bench --test python -- --nocapture
