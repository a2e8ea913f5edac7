#!/usr/bin/env bash
# The test command: sets up a fresh machine, then runs every Rust test (on lavapipe where
# there is no GPU) and, when PyTorch is installed, the weights-tools tests.
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=setup.sh
. scripts/setup.sh

cargo test --release --locked

if python3 -c "import torch, numpy, safetensors, skimage, cv2" >/dev/null 2>&1; then
    python3 -m pytest -q weights-tools/tests
else
    echo "test: PyTorch or OpenCV not installed; skipping weights-tools tests (pip install -r weights-tools/requirements.txt)"
fi
