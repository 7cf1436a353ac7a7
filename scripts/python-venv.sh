#!/usr/bin/env bash
# The Python environment of the package's tests and experiments: a venv at
# $CARGO_TARGET_DIR/py-venv (default target/py-venv) with
# python/requirements-test.txt from PyPI, (re)made when that file changes.
# Prints the venv's path. Concurrent calls (scripts/test.sh starts one while
# cargo compiles, the tests call it again) take turns on a lock file, so a
# call returns only once the venv is complete.
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-$PWD/target}"
venv="$target/py-venv"
req=python/requirements-test.txt
want=$(sha256sum "$req" | cut -d' ' -f1)
mkdir -p "$target"
exec 9> "$target/py-venv.lock"
if command -v flock > /dev/null; then flock 9; fi  # util-linux; without it, calls do not take turns
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$venv/.requirements.sha256" 2>/dev/null)" != "$want" ]; then
    echo "python-venv: installing $req into $venv" >&2
    rm -rf "$venv"
    mkdir -p "$target"
    python3 -m venv "$venv"
    start=$(date +%s)
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" >&2
    echo "python-venv: installed in $(( $(date +%s) - start )) s" >&2
    echo "$want" > "$venv/.requirements.sha256"
fi
echo "$venv"
