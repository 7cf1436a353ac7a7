#!/bin/bash
# Issue 12's ratio (learned depth <= 2.5x ground truth, same run), the main job (configs/quickstart.toml,
# 2 env actors x 8 envs, 196 updates = 100,352 env steps) with ground truth and with learned depth by
# each model given as name=weights@head (int16) or name=weights@head%precision (e.g. %int8), alternating,
# ROUNDS rounds (default 3), each run under /usr/bin/time (CPU seconds). PAUSE="pid ..." SIGSTOPs those
# processes (e.g. a depth-train) meanwhile.
#   BIN=path/to/colonav bash e2e.sh name=weights@head[%precision] ... > e2e.out
cd "$(dirname "$0")/../../../.."
BIN=${BIN:?set BIN to the colonav binary}
[ -n "${PAUSE:-}" ] && kill -STOP $PAUSE && trap 'kill -CONT $PAUSE' EXIT
echo "start $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg) $(lscpu | grep 'Model name' | tr -s ' ') binary $BIN ($(md5sum < $BIN | cut -c1-12))"
for r in $(seq 1 ${ROUNDS:-3}); do
  echo "=== round $r ground truth load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $BIN train configs/quickstart.toml --out /tmp/e2e_gt 2>&1 | tail -2
  rm -rf /tmp/e2e_gt
  for m in "$@"; do
    n=${m%%=*}; wh=${m#*=}; w=${wh%@*}; hp=${wh##*@}; h=${hp%\%*}; p=int16
    [ "$hp" != "$h" ] && p=${hp#*%}
    echo "=== round $r learned depth $n ($w, head $h, $p) load $(cut -d' ' -f1-3 /proc/loadavg)"
    RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P user %U s sys %S s wall %e s" $BIN train configs/quickstart.toml \
      --set 'nav.depth_source="model"' --set "nav.depth_weights=\"$w\"" --set "nav.depth_precision=\"$p\"" --set "nav.depth_head_size=$h" --out /tmp/e2e_ld 2>&1 | tail -2
    rm -rf /tmp/e2e_ld
  done
done
echo "end $(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg)"
