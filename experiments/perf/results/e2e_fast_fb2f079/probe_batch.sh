#!/bin/bash
cd /work/main
echo "load $(cut -d' ' -f1-3 /proc/loadavg)"
RAYON_NUM_THREADS=2 /work/bin/colonav-fb2f079 bench-depth --models models/depth_c0_depthcolnet_fast.safetensors --impls int16 --batches 2,4,8,16,32 --head-size 56 --seconds 1 --repeats 3 --threads 2 2>&1 | grep "^|" 
RAYON_NUM_THREADS=1 /work/bin/colonav-fb2f079 bench-depth --models models/depth_c0_depthcolnet_fast.safetensors --impls int16 --batches 1,2,4,8 --head-size 56 --seconds 1 --repeats 3 --threads 1 2>&1 | grep "^|" 
