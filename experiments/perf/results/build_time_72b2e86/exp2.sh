#!/bin/bash
# Exp 2: burn-flex alone (deps built): compile CPU and wall at release settings vs per-package overrides.
cd /work/wt/bt2
export CARGO_TARGET_DIR=/work/wt/bt2-target RUSTC_WRAPPER=/work/notes/bt/wrap.sh
git checkout -q Cargo.toml Cargo.lock
cargo build --release --locked -p colonav -q 2>&1 | tail -2   # simd deps back
for v in base "opt-level = 2" "codegen-units = 64" "opt-level = 1"; do
  git checkout -q Cargo.toml Cargo.lock
  if [ "$v" != base ]; then printf '\n[profile.release.package.burn-flex]\n%s\n' "$v" >> Cargo.toml; else printf '\n[profile.release.package.burn-flex]\ncodegen-units = 16\n' >> Cargo.toml; fi
  echo "=== $v start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
  BT_CPU_LOG=/work/notes/bt/exp2.log /usr/bin/time -f "total %U %S %e" cargo build --release --locked -p burn-flex 2>&1 | tail -1
  tail -1 /work/notes/bt/exp2.log
done
git checkout -q Cargo.toml Cargo.lock
echo "end $(date -u +%T)"
