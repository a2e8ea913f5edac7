#!/usr/bin/env bash
# The test command: sets up a fresh machine, then runs every Rust test (on lavapipe where
# there is no GPU) and the weights-tools tests (the PyTorch reference, exporter, golden files)
# in the project's Python environment (scripts/python-env.sh: .venv, made on first use; the
# registry's torch wheel is a CUDA build of about 3 GB with its libraries, which runs on the
# CPU).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=setup.sh
. scripts/setup.sh
install_test_tools

cargo test --release --locked

# shellcheck source=python-env.sh
. scripts/python-env.sh
python_env_require weights-tools/requirements.txt
"$DRNET_PYTHON" -m pytest -q weights-tools/tests
