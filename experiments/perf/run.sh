#!/usr/bin/env bash
# Benchmarks that compare like with like, in one invocation:
#   1. DepthColNet inference: colonav's engine (f32, bf16) and the burn
#      reference against PyTorch + transformers (f32, bf16 autocast), same
#      architectures (cpu_base, design_192x12_112), same frames and steps,
#      same thread count, back to back, ROUNDS times alternating;
#   2. the PPO update of the [128, 64] D2RL net at minibatch 1k/4k/16k/64k:
#      burn's autodiff and colonav's hand-written gradients (colonav bench
#      --only ppo, back to back per size) then PyTorch (bench_ppo_torch.py),
#      ROUNDS times alternating;
#   3. end to end: colonav bench (bare loop, synchronous trainer, 2 env
#      actors) with ground-truth depth and, given the navigation weights,
#      with learned depth (bf16, head 56, as the navigation presets).
# Every figure is written with the load average beside it; the run refuses to
# start when the 1-minute load average is above 0.5 per core (--force runs
# anyway and says so in the summary).
#
#   bash experiments/perf/run.sh [--only depth,ppo,e2e] [--threads T] [--rounds R]
#                                [--seconds S] [--force] [--quick]
#
# --only picks parts (default: all three); --seconds is the measuring time per
# case (default 2; --quick: 0.5 and 5 end-to-end updates). The PyTorch side
# runs in $COLONAV_PARITY_VENV (default target/parity-venv, made on first use;
# the PPO part needs only torch, so e.g. scripts/python-venv.sh's venv serves).
#
# Output: experiments/perf/results/<commit>/ (raw JSON + summary.md).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
THREADS=2
ROUNDS=3
FORCE=0
QUICK=0
ONLY=depth,ppo,e2e
SECONDS_PER=
usage="usage: $0 [--only depth,ppo,e2e] [--threads T] [--rounds R] [--seconds S] [--force] [--quick]"
while [ $# -gt 0 ]; do
  case "$1" in
    --threads) THREADS="$2"; shift 2 ;;
    --rounds) ROUNDS="$2"; shift 2 ;;
    --only) ONLY="$2"; shift 2 ;;
    --seconds) SECONDS_PER="$2"; shift 2 ;;
    --force) FORCE=1; shift ;;
    --quick) QUICK=1; shift ;;
    *) echo "$usage" >&2; exit 2 ;;
  esac
done
want() { [[ ",$ONLY," == *",$1,"* ]]; }
for part in ${ONLY//,/ }; do
  case "$part" in depth|ppo|e2e) ;; *) echo "perf: unknown part '$part' in --only ($usage)" >&2; exit 2 ;; esac
done
cores=$(nproc)
load1=$(cut -d' ' -f1 /proc/loadavg)
if awk -v l="$load1" -v c="$cores" 'BEGIN { exit !(l > 0.5 * c) }'; then
  if [ "$FORCE" = 0 ]; then
    echo "perf: load average $load1 on $cores cores is above 0.5 per core: figures would not be a ratio of frameworks (--force to run anyway)" >&2
    exit 1
  fi
  echo "perf: load average $load1 on $cores cores (above 0.5 per core; --force)" >&2
fi

bash scripts/setup.sh
cargo build --release -p colonav-actors --locked --quiet
BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/colonav"
COMMIT=$(git rev-parse --short=12 HEAD)
DIRTY=$(git status --porcelain --untracked-files=no | head -c1)
OUT="experiments/perf/results/$COMMIT${DIRTY:+-dirty}"
mkdir -p "$OUT"

# The PyTorch side's venv (the depth parity venv: CPU torch where the CPU index
# is reachable, else PyPI's; transformers, safetensors, numpy).
VENV="${COLONAV_PARITY_VENV:-$ROOT/target/parity-venv}"
PY="$VENV/bin/python"
NEED="torch"
want depth && NEED="torch, transformers"
if [ ! -x "$PY" ] || ! "$PY" -c "import $NEED" 2>/dev/null; then
  [ -x "$PY" ] || python3 -m venv "$VENV"
  "$PY" -c "import torch" 2>/dev/null \
    || "$PY" -m pip install --quiet --timeout 10 --retries 0 --index-url https://download.pytorch.org/whl/cpu torch 2>/dev/null \
    || "$PY" -m pip install --quiet torch
  if want depth; then "$PY" -m pip install --quiet transformers safetensors numpy; fi
fi

if [ -z "$SECONDS_PER" ]; then
  SECONDS_PER=2
  [ "$QUICK" = 1 ] && SECONDS_PER=0.5
fi
export RAYON_NUM_THREADS="$THREADS" OMP_NUM_THREADS="$THREADS" MKL_NUM_THREADS="$THREADS"
{
  echo "commit $COMMIT${DIRTY:+ (with uncommitted changes)}"
  echo "date $(date -u +%FT%TZ)"
  echo "parts $ONLY; threads $THREADS, rounds $ROUNDS, $SECONDS_PER s per case, cores $cores"
  [ "$FORCE" = 1 ] && echo "forced: started above 0.5 load per core, figures are not a ratio of frameworks"
  echo "cpu $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
  echo "load average at start: $(cut -d' ' -f1-3 /proc/loadavg)"
} > "$OUT/run.txt"

for r in $(seq 1 "$ROUNDS"); do
  echo "perf: round $r/$ROUNDS (load $(cut -d' ' -f1 /proc/loadavg))" >&2
  if want depth; then
    "$BIN" bench-depth --threads "$THREADS" --batches 1,8,32 --models cpu_base,design_192x12_112 \
      --impls burn,f32,bf16 --seconds "$SECONDS_PER" --repeats 3 --json "$OUT/depth_colonav_$r.json" > "$OUT/depth_colonav_$r.md"
    "$PY" experiments/perf/bench_depth_torch.py --threads "$THREADS" --batches 1,8,32 --models cpu_base,design_192x12_112 \
      --precision f32,bf16 --seconds "$SECONDS_PER" --repeats 3 --json "$OUT/depth_torch_$r.json" > "$OUT/depth_torch_$r.md"
  fi
  if want ppo; then
    # burn and colonav (hand-written) per minibatch size, then PyTorch; same threads.
    "$BIN" bench configs/quickstart.toml --only ppo --seconds "$SECONDS_PER" --json "$OUT/ppo_colonav_$r.json" > "$OUT/ppo_colonav_$r.md"
    "$PY" experiments/perf/bench_ppo_torch.py --threads "$THREADS" --seconds "$SECONDS_PER" --json "$OUT/ppo_torch_$r.json" > "$OUT/ppo_torch_$r.md"
  fi
done

# The navigation model (its own architecture: adapters + CDEB) and the end to end.
W=runs/depth/depth_c0_depthcolnet_nav/last.safetensors
if ! want e2e; then
  :
elif [ -f "$W" ]; then
  "$BIN" bench-depth --threads "$THREADS" --batches 8,32 --models "$W" --impls f32,bf16 --seconds "$SECONDS_PER" --repeats 3 \
    --json "$OUT/depth_nav.json" > "$OUT/depth_nav.md"
  "$BIN" bench-depth --threads "$THREADS" --batches 8,32 --models "$W" --impls bf16 --head-size 56 --seconds "$SECONDS_PER" --repeats 3 \
    --json "$OUT/depth_nav_head56.json" > "$OUT/depth_nav_head56.md"
  DEPTH=(--depth-weights "$W" --depth-precision bf16 --depth-head-size 56)
else
  echo "perf: no navigation weights at $W (bash experiments/baselines/depth_model.sh): no learned-depth end-to-end rows" >&2
  DEPTH=()
fi
UPDATES=40
[ "$QUICK" = 1 ] && UPDATES=5
if want e2e; then
  "$BIN" bench configs/quickstart.toml --only bare,sync,t2 --updates "$UPDATES" "${DEPTH[@]}" --json "$OUT/e2e.json" > "$OUT/e2e.md"
fi
echo "load average at end: $(cut -d' ' -f1-3 /proc/loadavg)" >> "$OUT/run.txt"
python3 experiments/perf/summarize.py "$OUT" > "$OUT/summary.md"
cat "$OUT/summary.md"
