#!/usr/bin/env bash
# Puts the committed DepthColNet weights (models/, provenance in
# models/README.md) where the configs read them (runs/depth/<name>/last.safetensors),
# after checking each file against models/SHA256SUMS. Skips a destination that
# already holds the same bytes; refuses to overwrite different ones (a model you
# rebuilt with experiments/baselines/depth_model.sh) unless --force.
#   bash scripts/install_models.sh [--force]
set -euo pipefail
cd "$(dirname "$0")/.."
force=0
[ "${1:-}" = "--force" ] && force=1
( cd models && sha256sum --quiet -c SHA256SUMS ) || { echo "install_models: models/ does not match models/SHA256SUMS" >&2; exit 1; }
while read -r sum file; do
  name="${file%.safetensors}"
  dest="runs/depth/$name/last.safetensors"
  if [ -f "$dest" ]; then
    if [ "$(sha256sum < "$dest" | cut -d' ' -f1)" = "$sum" ]; then echo "install_models: $dest is already these weights"; continue; fi
    if [ $force -eq 0 ]; then echo "install_models: $dest holds other weights (yours?); --force replaces them" >&2; exit 1; fi
  fi
  mkdir -p "$(dirname "$dest")"
  cp "models/$file" "$dest.tmp" && mv "$dest.tmp" "$dest"
  echo "install_models: $dest ← models/$file (sha256 $sum)"
done < models/SHA256SUMS
