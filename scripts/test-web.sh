#!/usr/bin/env bash
# The web page's test: builds the page (scripts/build-web.sh), the native engine's
# disparity of the sample pair at scale 1 (the reference, as a PFM), installs Debian's
# Chromium and playwright-core (npm, web/test/package-lock.json) when missing, and runs
# web/test/page.test.mjs: headless Chromium loads the page from a local server, runs the
# sample on its WebGPU (SwiftShader on a machine without a GPU) and the page's disparity must
# equal the native one within the golden tests' bound; a screenshot goes to target/web/page.png.
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=setup.sh
. scripts/setup.sh

t0=$(date +%s)
bash scripts/build-web.sh
t1=$(date +%s)

if [ ! -x /usr/bin/chromium ]; then
    echo "test-web: installing Debian's chromium"
    sudo_if_needed apt-get update -qq
    DEBIAN_FRONTEND=noninteractive sudo_if_needed apt-get install -y -qq chromium >/dev/null
fi
if ! command -v node >/dev/null 2>&1; then
    echo "test-web: installing node and npm"
    sudo_if_needed apt-get update -qq
    DEBIAN_FRONTEND=noninteractive sudo_if_needed apt-get install -y -qq nodejs npm >/dev/null
fi
(cd web/test && npm ci --no-audit --no-fund --loglevel=error)
t2=$(date +%s)

cargo build --release --locked
ref=target/web/native
./target/release/drnet-wgpu infer samples/left.png samples/right.png --scale 1 --outputs pfm --out "$ref"
t3=$(date +%s)

(cd web/test && DRNET_WEB_REFERENCE="$PWD/../../$ref/left_disp.pfm" node --test page.test.mjs)
t4=$(date +%s)
echo "test-web: build $((t1 - t0)) s, browser and npm $((t2 - t1)) s, native reference $((t3 - t2)) s, browser test $((t4 - t3)) s"
