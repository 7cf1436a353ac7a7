#!/bin/bash
# alternate camera_probe of the given lib test binaries, ROUNDS rounds, CPU 1, everything else paused
STOPPED=$(pgrep -f "depth-train|rustc|cargo build|cargo test" | tr '\n' ' ')
[ -n "$STOPPED" ] && kill -STOP $STOPPED
trap '[ -n "$STOPPED" ] && kill -CONT $STOPPED' EXIT
sleep 1
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg) paused: $STOPPED"
for r in $(seq 1 ${ROUNDS:-6}); do
  for b in "$@"; do
    echo "round $r $b load $(cut -d' ' -f1 /proc/loadavg): $(CAMERA_PROBE_ROUNDS=${PR:-1000} CAMERA_PROBE_LEVEL=avx512 taskset -c 1 /work/bin/$b --ignored --exact sim::camera::tests::camera_probe --nocapture 2>&1 | grep -o 'probe Avx.*' | sed 's/, hashes.*//')"
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
