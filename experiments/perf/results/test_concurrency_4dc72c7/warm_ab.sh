#!/usr/bin/env bash
# Warm A/B of the test command's run phase (nothing left to compile): A = the old
# command, `cargo test --workspace --locked --profile bench` (cargo runs the test
# binaries one after another), B = `bash scripts/test.sh` at 4dc72c7 (every binary at
# once, scripts/run_tests.py). Alternating, 2 rounds; run under /work/bin/quiet_all
# (the background sweep SIGSTOPped). Usage: bash warm_ab.sh > warm_ab.out 2>&1
set -u
cd "$(git rev-parse --show-toplevel)"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-/work/fresh/target} RUST_TEST_THREADS=4
for round in 1 2; do
  for side in A B; do
    echo "== round $round side $side load $(cut -d' ' -f1-3 /proc/loadavg) $(date +%T)"
    if [ $side = A ]; then
      /usr/bin/time -f "$side wall %e s cpu %P user %U sys %S" cargo test --workspace --locked --profile bench > /tmp/ab_$side.log 2>&1
    else
      /usr/bin/time -f "$side wall %e s cpu %P user %U sys %S" bash scripts/test.sh > /tmp/ab_$side.log 2>&1
    fi
    echo "rc $?"; tail -1 /tmp/ab_$side.log
    grep -E '^test result|^  (ok|FAILED)' /tmp/ab_$side.log
  done
done
