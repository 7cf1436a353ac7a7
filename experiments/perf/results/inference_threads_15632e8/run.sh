#!/bin/bash
# learned-depth main job (60 updates = 30,720 env steps), release build of 15632e8, runtime.inference_threads 2 (default: one per core) vs 3, alternating
cd "$(dirname "$0")/../../../.."
B=/work/bin/colonav-15632e8
L=(--set 'nav.depth_source="model"' --set 'nav.depth_weights="models/depth_c0_depthcolnet_fast.safetensors"' --set 'nav.depth_precision="int16"' --set 'nav.depth_head_size=56' --max-updates 60)
for r in 1 2 3; do for t in 2 3; do
  echo "=== round $r inference_threads $t load $(cut -d' ' -f1-3 /proc/loadavg)"
  RAYON_NUM_THREADS=2 /usr/bin/time -f "cpu %P wall %e s" $B train configs/quickstart.toml "${L[@]}" --set "runtime.inference_threads=$t" --out /tmp/it_run 2>&1 | tail -2
  rm -rf /tmp/it_run
done; done
