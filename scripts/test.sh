#!/usr/bin/env bash
# The test command: sets up a fresh machine, then runs every Rust test (on lavapipe where
# there is no GPU), then in the project's Python environment (scripts/python-env.sh: .venv,
# made on first use) the Python package's tests and the weights-tools tests (the PyTorch
# reference, exporter, golden files; the registry's torch wheel is a CUDA build of about 3 GB
# with its libraries, which runs on the CPU).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=setup.sh
. scripts/setup.sh
install_test_tools

cargo test --release --locked

# shellcheck source=python-env.sh
. scripts/python-env.sh

# The Python package (python/): pip builds it into target/ from the library compiled above, then
# its tests run against the command line just built; Open3D (for Volume.to_open3d) and Ray (for
# the Ray Data pipeline, on a local two-worker cluster the test starts and stops) are installed
# for them only, never needed by the package itself.
if ! dpkg -s libusb-1.0-0 >/dev/null 2>&1; then   # Open3D's wheel links it
    sudo_if_needed apt-get update -qq
    DEBIAN_FRONTEND=noninteractive sudo_if_needed apt-get install -y -qq libusb-1.0-0 >/dev/null
fi
python_env_require python/requirements-test.txt
"$DRNET_PYTHON" -m pip install -q --disable-pip-version-check ./python
"$DRNET_PYTHON" -m pytest -q python/tests

python_env_require weights-tools/requirements.txt
"$DRNET_PYTHON" -m pytest -q weights-tools/tests
