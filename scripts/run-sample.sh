#!/usr/bin/env bash
# The main job: sets up a fresh machine, builds, and runs depth estimation on the bundled
# sample pair with the bundled default weights, writing the outputs to out/.
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=setup.sh
. scripts/setup.sh

cargo build --release --locked
./target/release/drnet-wgpu infer samples/left.png samples/right.png --out out "$@"
echo "outputs in $(pwd)/out"
