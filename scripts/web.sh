#!/usr/bin/env bash
# Builds the web page (scripts/build-web.sh) and serves it on http://localhost:${PORT:-8000}/
# (python3's http.server, loopback only). Open that address in a browser with WebGPU
# (Chrome or Edge 113+; WebGPU needs localhost or https). Ctrl-C stops the server.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build-web.sh
port="${PORT:-8000}"
echo "web: serving web/dist on http://localhost:$port/ (Ctrl-C to stop)"
exec python3 -m http.server "$port" --bind 127.0.0.1 --directory web/dist
