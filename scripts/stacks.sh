#!/usr/bin/env bash
# Measures the rows of docs/drivers.md's table of stacks on this machine, one stack after the
# other: Mesa 22 lavapipe (the system's), Mesa 25 lavapipe (bookworm-backports), SwiftShader
# (Vulkan), wgpu's GL backend on llvmpipe, and Chromium's WebGPU (Dawn on SwiftShader). For each:
# the adapter, its subgroup sizes and the limits that bound the engine (`drnet-wgpu info`),
# the self-check's time in a fresh process, and the network on the bundled sample pair
# (370x250, scale 1, the default weights): `drnet-wgpu bench --runs 2` (after a warm-up) on the
# native stacks, the page's first and second forward in the browser. Run it on an idle
# machine: the figures are wall times. It needs a release build, scripts/build-web.sh's page
# and the browser test's packages (scripts/test-web.sh installs them).
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/drnet-xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR"
bin=./target/release/drnet-wgpu
[ -x "$bin" ] || { echo "stacks: build first (cargo build --release)" >&2; exit 1; }
echo "stacks: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"

native() {
    local driver="$1"
    echo "=== $driver"
    scripts/mesa.sh "$driver" -- "$bin" info 2>&1 \
        | grep -E '^chosen|max_texture_dimension_3d|max_buffer_size|max_storage_buffer_binding_size|subgroups|int64|^self-check|^error' || true
    scripts/mesa.sh "$driver" -- "$bin" bench --width 370 --height 250 --scale 1 --runs 2 --warmup 1 \
        --weights weights/drnet-default.safetensors 2>&1 | grep -iE 'total|forward|fps|^error' | head -n 4 || true
}

native system
native 25
native swiftshader
echo "=== gl"
"$bin" info --adapter gl 2>&1 | grep -E '^chosen|max_texture_dimension_3d|subgroups|^error' || true
echo "=== chromium webgpu"
(cd web/test && node stack.mjs)
echo "stacks: load after $(cut -d' ' -f1-3 /proc/loadavg)"
