#!/bin/bash
# The README's main job (quickstart, 2 env actors x 8 envs, ground truth), 3 runs; then bench t2 x 3
cd /work/main
for i in 1 2 3; do
  echo "=== train run $i $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /work/bin/colonav-6fcb9e6 train configs/quickstart.toml --out /tmp/qsr/run$i 2>&1 | tail -1
  rm -rf /tmp/qsr/run$i
done
for i in 1 2 3; do
  echo "=== bench t2 $i $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /work/bin/colonav-6fcb9e6 bench configs/quickstart.toml --only t2 --updates 20 2>/dev/null | grep "^| actors" | cut -d'|' -f2-5,13-16
done
echo "end $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
