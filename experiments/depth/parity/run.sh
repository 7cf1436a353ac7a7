#!/usr/bin/env bash
# Builds the DepthColNet parity fixture: a small random-initialised
# `DepthAnythingForDepthEstimation` (transformers), its safetensors weights,
# config.json, a fixed input and the reference output (.npy).
#
# Usage: experiments/depth/parity/run.sh [OUT_DIR]
#   OUT_DIR defaults to experiments/depth/parity/fixture.
# The Python environment is a venv under target/ (gitignored), created and
# filled by this script: CPU torch (the CPU wheel index when reachable, else the
# default index), transformers, safetensors, numpy.
# Exit code 3: the Python packages could not be installed.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../../.." && pwd)"
OUT="${1:-$HERE/fixture}"
VENV="${COLONAV_PARITY_VENV:-$ROOT/target/parity-venv}"
PY="$VENV/bin/python"

if [ ! -x "$PY" ]; then
  python3 -m venv "$VENV" || { echo "parity: cannot create venv at $VENV" >&2; exit 3; }
fi
if ! "$PY" -c "import torch, transformers, safetensors, numpy" 2>/dev/null; then
  "$PY" -m pip install --quiet --upgrade pip || true
  if ! "$PY" -c "import torch" 2>/dev/null; then
    "$PY" -m pip install --quiet --timeout 10 --retries 0 \
        --index-url https://download.pytorch.org/whl/cpu torch 2>/dev/null \
      || "$PY" -m pip install --quiet torch \
      || { echo "parity: cannot install torch" >&2; exit 3; }
  fi
  "$PY" -m pip install --quiet transformers safetensors numpy \
    || { echo "parity: cannot install transformers/safetensors/numpy" >&2; exit 3; }
fi
mkdir -p "$OUT"
"$PY" "$HERE/make_fixture.py" --out "$OUT"
