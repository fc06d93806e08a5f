#!/usr/bin/env bash
# Install (if needed) and run the whole test suite, hardware-in-the-loop tests against the mock KUKA included.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh train,dev
.venv/bin/python -m pytest "$@"
