#!/bin/bash
# Both README commands on a fresh machine, back to back: a fresh clone of main at 5e41a5c, empty
# target, no apt packages, crates or wheels cached (this session's new VM, nothing else running).
cd /work && rm -rf /work/fresh && git clone -q /work/main /work/fresh && cd /work/fresh
echo "load start: $(cat /proc/loadavg)"; s=$(date +%s)
bash scripts/quickstart.sh > quickstart.log 2>&1
echo "quickstart rc=$? secs=$(( $(date +%s)-s )) load: $(cat /proc/loadavg)"; s2=$(date +%s)
bash .ci/run > ci.log 2>&1
echo "ci rc=$? secs=$(( $(date +%s)-s2 )) total=$(( $(date +%s)-s )) load: $(cat /proc/loadavg)"
