#!/bin/bash
cd /work/main
for i in $(seq 1 10); do
echo "== invocation $i, $(date -u +%FT%TZ), load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 /work/bin/colonav-fb2f079 bench configs/quickstart.toml --only h2 --updates 50 --json /tmp/h2q/series_$i.json 2>/dev/null | grep -A3 "^| layout" | tail -2
done
echo "end $(date -u +%FT%TZ), load $(cut -d' ' -f1-3 /proc/loadavg)"
