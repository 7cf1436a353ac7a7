#!/bin/bash
# usage: pin.sh LAYOUT  (none | split | pair); runs the learned main job and pins its threads by name
LAYOUT=$1
BIN=/work/bin/colonav-c039fde
cd /work/main
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56')
RAYON_NUM_THREADS=2 $BIN train configs/quickstart.toml "${L[@]}" --out ${OUT:-/tmp/pin}/run_$LAYOUT > ${OUT:-/tmp/pin}/out_$LAYOUT 2>&1 &
PID=$!
if [ "$LAYOUT" != none ]; then
  for i in $(seq 1 100); do
    sleep 0.1
    declare -A seen=()
    n=0
    for t in /proc/$PID/task/*; do
      c=$(cat $t/comm 2>/dev/null); tid=${t##*/}
      case "$LAYOUT:$c" in
        split:env*) taskset -pc 0 $tid >/dev/null; n=$((n+1));;
        split:depth-*) taskset -pc 1 $tid >/dev/null; n=$((n+1));;
        pair:env0|pair:depth-0) taskset -pc 0 $tid >/dev/null; n=$((n+1));;
        pair:env1|pair:depth-1) taskset -pc 1 $tid >/dev/null; n=$((n+1));;
      esac
    done
    [ $n -ge 4 ] && break
  done
  echo "pinned $n threads" >> ${OUT:-/tmp/pin}/out_$LAYOUT
fi
wait $PID
grep "env steps" ${OUT:-/tmp/pin}/out_$LAYOUT; tail -1 ${OUT:-/tmp/pin}/out_$LAYOUT
rm -rf ${OUT:-/tmp/pin}/run_$LAYOUT
