cd /work/main
rm -rf /tmp/pq && RAYON_NUM_THREADS=2 perf record -F 999 -g -o /tmp/perf_gt.data /work/bin/colonav-20c3bc3 train configs/quickstart.toml --out /tmp/pq 2>&1 | tail -3
