#!/bin/bash
# Exp 1: CPU per crate of `cargo build --release -p colonav` with burn's `simd` feature, then without.
cd /work/wt/bt2
export CARGO_TARGET_DIR=/work/wt/bt2-target RUSTC_WRAPPER=/work/notes/bt/wrap.sh
echo "base start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
BT_CPU_LOG=/work/notes/bt/exp1_base.log /usr/bin/time -f "%U %S %e" cargo build --release --locked -p colonav 2>&1 | tail -2
sed -i 's/features = \["std", "flex", "autodiff", "simd", "rayon"\]/features = ["std", "flex", "autodiff", "rayon"]/' Cargo.toml
grep -n '^burn = ' Cargo.toml
echo "nosimd start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
BT_CPU_LOG=/work/notes/bt/exp1_nosimd.log /usr/bin/time -f "%U %S %e" cargo build --release -p colonav 2>&1 | tail -2
echo "end $(date -u +%T)"
