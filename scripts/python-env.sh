#!/usr/bin/env bash
# The project's Python environment: a virtual environment in .venv (or $DRNET_VENV) holding
# weights-tools/requirements.txt (PyTorch, numpy, safetensors, scikit-image, OpenCV, pytest:
# the PyTorch reference, exporter, golden files and their tests). Made once; a later call
# installs only what changed in the requirements. Sourced, it sets DRNET_PYTHON to the
# environment's interpreter; run, it prints that path.
#
#   . scripts/python-env.sh && "$DRNET_PYTHON" -m pytest -q weights-tools/tests
#
# The registry's torch wheel is a CUDA build (about 3 GB with its libraries); it runs on the
# CPU. Nothing outside the environment is touched (Debian's python3-venv is installed when
# the interpreter has no venv module).
set -euo pipefail

_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_venv="${DRNET_VENV:-$_root/.venv}"
_python="${PYTHON:-python3}"

command -v "$_python" >/dev/null 2>&1 || { echo "python-env: no $_python (install Python 3.9 or newer)" >&2; exit 1; }
if [ ! -x "$_venv/bin/python" ]; then
    if ! "$_python" -m venv --help >/dev/null 2>&1; then
        echo "python-env: installing python3-venv"
        if [ "$(id -u)" -eq 0 ]; then apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
        else sudo apt-get update -qq && sudo apt-get install -y -qq python3-venv >/dev/null; fi
    fi
    echo "python-env: making $_venv"
    "$_python" -m venv "$_venv"
fi
_req="$_root/weights-tools/requirements.txt"
_stamp="$_venv/.requirements.sha256"
_want="$(sha256sum "$_req" | cut -d' ' -f1)"
if [ "$(cat "$_stamp" 2>/dev/null)" != "$_want" ]; then
    echo "python-env: installing weights-tools/requirements.txt into $_venv (PyTorch is a large download the first time)"
    _t0=$(date +%s)
    "$_venv/bin/python" -m pip install -q --disable-pip-version-check -r "$_req"
    echo "$_want" >"$_stamp"
    echo "python-env: installed in $(( $(date +%s) - _t0 )) s"
fi
export DRNET_PYTHON="$_venv/bin/python"
if [ "${BASH_SOURCE[0]}" = "$0" ]; then echo "$DRNET_PYTHON"; fi
