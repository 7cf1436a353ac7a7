#!/bin/bash
# Test phase only (build warm), back to back: scripts/test.sh before (cargo runs the test binaries in turn) and after (two lanes).
# Ran in the checkout at d3b8c7e: scripts/test_old.sh was d3b8c7e:scripts/test.sh, scripts/test.sh was test_two_lanes.sh (with run_test_binaries.py) from this directory.
cd /work/main
for v in ${VARIANTS:-old new}; do
  echo "=== $v start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
  if [ $v = old ]; then s=scripts/test_old.sh; else s=scripts/test.sh; fi
  /usr/bin/time -f "$v: %e s wall, %U+%S CPU-s" bash $s > /work/notes/testrun/$v.log 2>&1
  echo "rc=$?"; tail -1 /work/notes/testrun/$v.log
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
