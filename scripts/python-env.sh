#!/usr/bin/env bash
# The project's one Python environment: a virtual environment in .venv (or $DRNET_VENV), made
# on first use (Debian's python3-venv is installed when the interpreter has no venv module).
# Sourced, it sets DRNET_PYTHON to the environment's interpreter and defines
# `python_env_require FILE...`, which pip-installs requirement files into it, each again only
# when it changed; run, it prints the interpreter's path. Nothing outside the environment is
# touched.
#
#   . scripts/python-env.sh
#   python_env_require python/requirements-test.txt
#   "$DRNET_PYTHON" -m pip install -q ./python && "$DRNET_PYTHON" -m pytest -q python/tests
set -euo pipefail

_drnet_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_drnet_venv="${DRNET_VENV:-$_drnet_root/.venv}"
_drnet_py="${PYTHON:-python3}"

command -v "$_drnet_py" >/dev/null 2>&1 || { echo "python-env: no $_drnet_py (install Python 3.9 or newer)" >&2; exit 1; }
if [ ! -x "$_drnet_venv/bin/python" ]; then
    if ! "$_drnet_py" -m venv --help >/dev/null 2>&1 || ! "$_drnet_py" -c "import ensurepip" >/dev/null 2>&1; then
        echo "python-env: installing python3-venv"
        if [ "$(id -u)" -eq 0 ]; then apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
        else sudo apt-get update -qq && sudo apt-get install -y -qq python3-venv >/dev/null; fi
    fi
    echo "python-env: making $_drnet_venv"
    "$_drnet_py" -m venv "$_drnet_venv"
    "$_drnet_venv/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip
fi
export DRNET_PYTHON="$_drnet_venv/bin/python"

# pip install -r FILE for each FILE (relative to the repository) whose contents changed since
# it was last installed into the environment (a sha256 stamp per file in the environment).
# pip keeps no copy of the downloads (--no-cache-dir): the registry's torch is a CUDA build whose
# wheels (~3.5 GB) would otherwise stay in the cache beside the ~7 GB they install, on a disk that
# also holds the Rust build; what the environment needs is said before it starts.
python_env_require() {
    local f want stamp t0
    for f in "$@"; do
        want="$(sha256sum "$_drnet_root/$f" | cut -d' ' -f1)"
        stamp="$_drnet_venv/.requirements-$(echo "$f" | tr '/' '_').sha256"
        if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
            echo "python-env: installing $f into $_drnet_venv"
            t0=$(date +%s)
            df -h "$_drnet_venv" | awk 'NR == 2 { print "python-env: " $4 " free on the disk that holds the environment" }'
            "$DRNET_PYTHON" -m pip install -q --disable-pip-version-check --no-cache-dir -r "$_drnet_root/$f"
            echo "$want" >"$stamp"
            echo "python-env: $f installed in $(( $(date +%s) - t0 )) s"
        fi
    done
}

if [ "${BASH_SOURCE[0]}" = "$0" ]; then echo "$DRNET_PYTHON"; fi
