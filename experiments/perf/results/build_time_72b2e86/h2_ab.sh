#!/bin/bash
# h2 (the t2 layout on one host, then split over a rollout host on 127.0.0.1) with the cold-built binaries
# of A (5ce7e1e: zenoh at opt-level 3) and B (72b2e86: zenoh-only crates at opt-level 1), alternating, two rounds.
cd /tmp/bt-A
for r in 1 2; do for n in A B; do
  echo "=== round $r $n start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /tmp/bt-$n/target/release/colonav bench configs/quickstart.toml --only h2 --updates 20 2>/dev/null | grep -E '^\| (variant|actors)|split|host'
done; done
echo "end $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
