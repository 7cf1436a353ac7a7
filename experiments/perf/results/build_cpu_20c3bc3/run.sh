#!/bin/bash
# Cold, instrumented compile of both README commands at 20c3bc3: a fresh clone, an empty
# target directory, `cargo build --release -p colonav-actors` (the main job's build), then
# `cargo test --workspace --profile bench --no-run` (the test command's build). wrap.sh
# (RUSTC_WRAPPER; the one of ../build_time_72b2e86/, which this run used byte for byte) logs
# user+sys CPU seconds and wall of every rustc to cpu.log.
# Usage: bash run.sh > run.out 2>&1
here=$(cd "$(dirname "$0")" && pwd)
rm -rf /tmp/bt && git clone -q "$(git -C "$here" rev-parse --show-toplevel)" /tmp/bt && git -C /tmp/bt checkout -q 20c3bc3
cd /tmp/bt
export CARGO_TARGET_DIR=/tmp/bt-target RUSTC_WRAPPER=$here/../build_time_72b2e86/wrap.sh BT_CPU_LOG=$here/cpu.log
rm -rf /tmp/bt-target; : > "$BT_CPU_LOG"
echo "start $(date +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
/usr/bin/time -f "main build %e s %U user %S sys" cargo build --release --locked -p colonav-actors 2>&1 | tail -2
echo "mid $(date +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
/usr/bin/time -f "test build %e s %U user %S sys" cargo test --workspace --locked --profile bench --no-run 2>&1 | tail -8
echo "end $(date +%T)"
