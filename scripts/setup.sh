#!/usr/bin/env bash
# Installs what drnet-wgpu needs on a fresh Debian/Ubuntu machine: a Vulkan driver (Mesa's
# CPU driver lavapipe when no Vulkan driver is present) and a Rust toolchain if missing.
#
# DRNET_MESA=25 scripts/setup.sh also fetches Debian 12's bookworm-backports lavapipe (Mesa 25)
# into target/mesa/25 without touching the system's driver (scripts/mesa.sh), and prints how to
# run on it: on CPU-only Debian 12 machines it runs the network about 1.3x faster than
# Mesa 22.3 (docs/performance.md). The default stays the distribution's driver.
set -euo pipefail

case "${DRNET_MESA:-}" in
    ""|25) ;;
    *) echo "setup: DRNET_MESA=$DRNET_MESA: the only choice is 25 (bookworm-backports' Mesa 25)" >&2; exit 2 ;;
esac

have_vulkan_icd() {
    # (a loop, not `ls | grep`: under pipefail an empty second folder failed the pipeline)
    for f in /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json; do
        [ -e "$f" ] && return 0
    done
    return 1
}

sudo_if_needed() {
    if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi
}

if ! have_vulkan_icd; then
    echo "setup: no Vulkan driver found; installing Mesa's (lavapipe runs on the CPU)"
    sudo_if_needed apt-get update -qq
    DEBIAN_FRONTEND=noninteractive sudo_if_needed apt-get install -y -qq mesa-vulkan-drivers >/dev/null
fi

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup: no Rust toolchain; installing one with rustup"
    curl -sSf https://sh.rustup.rs | sh -s -- -y --profile minimal
    # shellcheck disable=SC1091
    . "$HOME/.cargo/env"
fi

# wgpu and vulkaninfo want a writable runtime dir
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/drnet-xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"

if [ "${DRNET_MESA:-}" = 25 ]; then
    "$(dirname "$0")/mesa.sh" 25 -- true
    echo "setup: Mesa 25 lavapipe ready; run with it: scripts/mesa.sh 25 -- COMMAND, or eval \"\$(scripts/mesa.sh 25)\" for this shell"
fi
