#!/bin/bash
cd /work/main
echo "load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 /work/bin/colonav-fb2f079 bench configs/quickstart.toml --only bare --updates 20 2>/dev/null | grep -A4 "Where a bare"
