#!/bin/bash
# Per-test wall times of the five test binaries (libtest JSON --report-time), as cargo test would run them.
cd /tmp/ci-clone2
D=/work/main/target/release/deps
echo "start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
for b in colonav-723ef053f3d90efc integration-383e8c462bd52a31 colonav-1df1b082e5124300 integration-25933ca636e27e29 python-4ee39c5e1ef536e8; do
  case $b in colonav-723*|integration-383*) cd /tmp/ci-clone2;; *) cd /tmp/ci-clone2/actors;; esac
  [ $b = python-4ee39c5e1ef536e8 ] && cd /tmp/ci-clone2/python
  s=$(date +%s.%N)
  RUSTC_BOOTSTRAP=1 $D/$b -Z unstable-options --format json --report-time > /work/notes/bt/tt_$b.json 2>/work/notes/bt/tt_$b.err
  echo "$b rc=$? wall $(echo "$(date +%s.%N) - $s" | bc) load $(cut -d' ' -f1-3 /proc/loadavg)"
done
