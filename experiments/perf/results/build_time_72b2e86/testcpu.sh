#!/bin/bash
# CPU (user+sys) and wall of each test binary, default threads (2); the actors integration binary also at 4 threads.
D=/work/main/target/release/deps
echo "start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
run() { # dir binary threads
  cd $1; /usr/bin/time -f "$2 threads=$3 user %U sys %S wall %e" env RUST_TEST_THREADS=$3 $D/$2 -q > /dev/null 2>/work/notes/bt/tc_$2_$3.err; tail -1 /work/notes/bt/tc_$2_$3.err
}
run /tmp/ci-clone2 colonav-723ef053f3d90efc 2
run /tmp/ci-clone2 integration-383e8c462bd52a31 2
run /tmp/ci-clone2/actors colonav-1df1b082e5124300 2
run /tmp/ci-clone2/actors integration-25933ca636e27e29 2
run /tmp/ci-clone2/actors integration-25933ca636e27e29 4
run /tmp/ci-clone2/python python-4ee39c5e1ef536e8 2
echo "end $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
