#!/usr/bin/env bash
# System packages the build needs, installed once: libclang for bindgen
# (iceoryx2's POSIX layer generates its bindings at build time).
set -euo pipefail
have_libclang() {
    compgen -G "/usr/lib/llvm-*/lib/libclang*.so*" >/dev/null || compgen -G "/usr/lib/x86_64-linux-gnu/libclang*.so*" >/dev/null
}
if ! have_libclang; then
    echo "setup: installing libclang-dev (needed by bindgen for iceoryx2)" >&2
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q libclang-dev >/dev/null \
        || { $SUDO apt-get update -q >/dev/null && $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q libclang-dev >/dev/null; }
fi
