#!/bin/bash
# Cold A/B of the two README commands, back to back in one invocation: fresh clone, empty target
# (crates and pip wheels cached on this VM), `bash scripts/quickstart.sh` then `bash scripts/test.sh`.
# A = main before the change, B = the build-time candidate.
for v in A:5ce7e1e B:72b2e86; do
  n=${v%%:*}; c=${v#*:}; d=/tmp/bt-$n
  rm -rf $d; git clone -q /work/main $d; cd $d; git checkout -q $c
  echo "=== $n $(git log --oneline -1 | cut -c1-60)"
  echo "quickstart start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
  /usr/bin/time -f "quickstart user %U sys %S wall %e" bash scripts/quickstart.sh > /work/notes/bt/cold_${n}_quickstart.log 2>&1; echo "rc=$?"
  tail -1 /work/notes/bt/cold_${n}_quickstart.log; grep -m1 Finished /work/notes/bt/cold_${n}_quickstart.log
  echo "test start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
  /usr/bin/time -f "test user %U sys %S wall %e" bash scripts/test.sh > /work/notes/bt/cold_${n}_test.log 2>&1; echo "rc=$?"
  tail -1 /work/notes/bt/cold_${n}_test.log; grep -m1 Finished /work/notes/bt/cold_${n}_test.log; grep 'test result' /work/notes/bt/cold_${n}_test.log | awk '{s+=$4; f+=$6} END {print "passed", s, "failed", f}'
  echo "end $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
done
