#!/usr/bin/env bash
# Install the runtime on a fresh Debian/Ubuntu machine into ./.venv (system library + Python packages).
# Usage: bash scripts/install.sh [extras]   (default extras: train,dev — torch CPU build for training/export,
#        and the test/lint tools). The runtime itself needs neither torch nor the dev tools.
set -euo pipefail
cd "$(dirname "$0")/.."
EXTRAS="${1:-train,dev}"
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
    # pyrealsense2 needs libusb-1.0 to import, even with no camera attached.
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libusb-1.0-0
fi
PY="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[${EXTRAS}]"
echo "installed into $(pwd)/.venv (extras: ${EXTRAS})"
