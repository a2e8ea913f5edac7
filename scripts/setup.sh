#!/usr/bin/env bash
# Installs what drnet-wgpu needs on a fresh Debian/Ubuntu machine: a Vulkan driver (Mesa's
# CPU driver lavapipe when no Vulkan driver is present) and a Rust toolchain if missing.
#
# On Debian 12 with Debian's lavapipe installed it also fetches bookworm-backports' Mesa 25
# lavapipe into target/mesa/25 without touching the system's driver (scripts/mesa.sh): it runs
# the network about 1.7x faster than Debian 12's Mesa 22.3 (docs/performance.md), and
# drnet-wgpu, its tests and examples then run on it by default where there is no GPU
# (src/gpu/driver.rs; the start-up self-check guards it). If the fetch fails, a warning says so
# and the installed driver runs.
#   DRNET_MESA=25      the same, a failed fetch being an error
#   DRNET_MESA=system  fetch nothing; drnet-wgpu runs on the installed driver (also at run time)
set -euo pipefail

case "${DRNET_MESA:-}" in
    ""|25|system) ;;
    *) echo "setup: DRNET_MESA=$DRNET_MESA: the choices are 25 (bookworm-backports' Mesa 25 lavapipe) and system" >&2; exit 2 ;;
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

# wgpu's GL backend needs EGL and a GL driver: the engine refuses that backend, and a test checks
# the refusal (tests/backends.rs)
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa\.so\.0'; then
    echo "setup: installing Mesa's EGL and GL drivers (wgpu's GL backend, tests/backends.rs)"
    sudo_if_needed apt-get update -qq
    DEBIAN_FRONTEND=noninteractive sudo_if_needed apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
fi

if ! command -v cargo >/dev/null 2>&1; then
    echo "setup: no Rust toolchain; installing one with rustup"
    curl -sSf https://sh.rustup.rs | sh -s -- -y --profile minimal
    # shellcheck disable=SC1091
    . "$HOME/.cargo/env"
fi

# What the tests need beyond the build (scripts/test.sh, scripts/test-drivers.sh call it):
# SPIRV-Tools for the SPIR-V validation in tests/drivers.rs.
install_test_tools() {
    if ! command -v spirv-val >/dev/null 2>&1; then
        echo "setup: installing spirv-tools (spirv-val) for tests/drivers.rs"
        sudo_if_needed apt-get update -qq
        DEBIAN_FRONTEND=noninteractive sudo_if_needed apt-get install -y -qq spirv-tools >/dev/null
    fi
}

# wgpu and vulkaninfo want a writable runtime dir
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/drnet-xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"

# the project's lavapipe: Debian 12, with Debian's lavapipe installed (it brings the libraries
# Mesa 25's shares with it)
is_bookworm() { [ -r /etc/os-release ] && (. /etc/os-release && [ "${ID:-}" = debian ] && [ "${VERSION_CODENAME:-}" = bookworm ]); }
have_lavapipe() {
    for f in /usr/share/vulkan/icd.d/lvp_icd*.json /etc/vulkan/icd.d/lvp_icd*.json; do
        [ -e "$f" ] && return 0
    done
    return 1
}
setup_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
case "${DRNET_MESA:-}" in
    system) echo "setup: DRNET_MESA=system: drnet-wgpu runs on the installed Vulkan driver" ;;
    25) "$setup_dir/mesa.sh" 25 >/dev/null ;;
    *)
        if is_bookworm && have_lavapipe; then
            "$setup_dir/mesa.sh" 25 >/dev/null \
                || echo "setup: warning: could not fetch Mesa 25 lavapipe (above); drnet-wgpu runs on the installed driver" >&2
        else
            echo "setup: not Debian 12 with Debian's lavapipe: drnet-wgpu runs on the installed Vulkan driver"
        fi
        ;;
esac
