#!/bin/bash
# Both README commands back to back from a fresh clone of main at commit $1 with an empty target
# directory (crates in ~/.cargo and pip wheels cached from earlier sessions on this VM; apt
# packages installed), nothing else running. Wall and CPU seconds of each (/usr/bin/time).
c=${1:?commit}
rm -rf /tmp/cold && git clone -q /work/main /tmp/cold && cd /tmp/cold && git checkout -q "$c" || exit 1
echo "commit $(git rev-parse --short HEAD); load start: $(cat /proc/loadavg)"
/usr/bin/time -f "quickstart wall %e s, user %U s, sys %S s, cpu %P" bash scripts/quickstart.sh > quickstart.log 2>&1
echo "quickstart rc=$? load: $(cat /proc/loadavg)"; tail -1 quickstart.log
/usr/bin/time -f "test command wall %e s, user %U s, sys %S s, cpu %P" bash .ci/run > ci.log 2>&1
echo "ci rc=$? load: $(cat /proc/loadavg)"; tail -1 ci.log
grep -E '^  (ok|FAILED)|test binaries in' ci.log
