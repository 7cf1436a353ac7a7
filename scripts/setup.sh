#!/usr/bin/env bash
# System packages the project needs, installed once (apt, as root or via sudo):
# - libclang-dev: bindgen generates iceoryx2's POSIX bindings at build time;
# - fonts-dejavu-core: the TrueType font `colonav report` draws plot text with;
# - ffmpeg: `colonav eval --video FILE.mp4` pipes frames to it (GIF needs nothing);
# - python3-venv: the Python package's tests run in their own venv (only
#   where the system Python lacks venv/ensurepip, e.g. Debian's python3).
set -euo pipefail
have_libclang() {
    # bindgen needs libclang *and* clang's headers: the -dev package, not only libclang1.
    if command -v dpkg-query >/dev/null; then
        dpkg-query -W -f='${Status}' libclang-dev 2>/dev/null | grep -q "install ok installed"
    else
        compgen -G "/usr/lib/llvm-*/lib/libclang.so" >/dev/null
    fi
}
need=()
have_libclang || need+=(libclang-dev)
[ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || need+=(fonts-dejavu-core)
python3 -c "import venv, ensurepip" 2>/dev/null || need+=(python3-venv)
lean=()
command -v ffmpeg >/dev/null || lean+=(ffmpeg)
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
install() { # install [apt-get options…] packages…: retried once after an index update
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q "$@" >/dev/null \
        || { $SUDO apt-get update -q >/dev/null && $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q "$@" >/dev/null; }
}
if [ ${#need[@]} -gt 0 ]; then
    echo "setup: installing ${need[*]}" >&2
    install "${need[@]}"
fi
if [ ${#lean[@]} -gt 0 ]; then
    # ffmpeg's recommended packages (codecs' extras, fonts) are not needed.
    echo "setup: installing ${lean[*]}" >&2
    install --no-install-recommends "${lean[@]}"
fi
