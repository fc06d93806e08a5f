#!/usr/bin/env bash
# Install the runtime on a fresh Debian/Ubuntu machine into ./.venv (system library + Python packages).
# Usage: bash scripts/install.sh [extras]   (default extras: train,dev — torch CPU build for training/export,
#        and the test/lint tools). The runtime itself needs neither torch nor the dev tools.
set -euo pipefail
cd "$(dirname "$0")/.."
EXTRAS="${1:-train,dev}"
APT=()
# pyrealsense2 needs libusb-1.0 to import, even with no camera attached.
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || APT+=(libusb-1.0-0)
# the compiled per-cycle kernels (setup.py) need a C++17 compiler
command -v g++ >/dev/null 2>&1 || APT+=(g++)
if [ "${#APT[@]}" -gt 0 ]; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${APT[@]}"
fi
PY="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# builds the kernels in place (runtime/executor/_rate_kernel*.so, safety/_check_kernel*.so): about a minute
.venv/bin/python -m pip install -q -e ".[${EXTRAS}]"
echo "installed into $(pwd)/.venv (extras: ${EXTRAS})"
