#!/usr/bin/env bash
# Installs the Python package drnet_wgpu from this clone in one command: the command line's
# driver set-up (scripts/setup.sh: lavapipe when there is no Vulkan driver, Rust when missing),
# then `pip install ./python` (maturin builds the extension into target/ from the compiled
# library) into the active virtual or conda environment, or, with none active, into the
# project's (.venv, scripts/python-env.sh). Extra arguments go to pip
# (--force-reinstall, -v, ...).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=setup.sh
. scripts/setup.sh
if [ -n "${VIRTUAL_ENV:-}${CONDA_PREFIX:-}" ]; then
    python="python"
    where=""
else
    # shellcheck source=python-env.sh
    . scripts/python-env.sh
    python="$DRNET_PYTHON"
    where="; use it with $(dirname "$DRNET_PYTHON")/python or after . $(dirname "$DRNET_PYTHON")/activate"
fi
"$python" -m pip install "$@" ./python
echo "install-python: drnet_wgpu installed into $("$python" -c 'import sys; print(sys.prefix)')${where}"
