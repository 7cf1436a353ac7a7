#!/usr/bin/env bash
# Stages the Python package built by cargo: python/colonav/*.py and the
# extension module target/<profile>/deps/lib_colonav.so (as
# colonav/_colonav.abi3.so) in target/<profile>/python-stage, replacing what
# was there; prints that directory (for PYTHONPATH). Nothing is written into
# the source tree. Usage: python-stage.sh [PROFILE_DIR] (default target/debug).
set -euo pipefail
cd "$(dirname "$0")/.."
profile="${1:-${CARGO_TARGET_DIR:-$PWD/target}/debug}"
lib=""
for n in lib_colonav.so lib_colonav.dylib; do
    [ -e "$profile/deps/$n" ] && lib="$profile/deps/$n"
done
[ -n "$lib" ] || { echo "python-stage: no extension module in $profile/deps (cargo build -p colonav-python)" >&2; exit 1; }
root="$profile/python-stage"
rm -rf "$root"
mkdir -p "$root/colonav"
cp python/colonav/*.py "$root/colonav/"
cp "$lib" "$root/colonav/_colonav.abi3.so"
echo "$root"
