#!/usr/bin/env bash
# Runs a command on a chosen Mesa lavapipe (the CPU Vulkan driver), or on SwiftShader, without
# touching the system's driver.
#
#   scripts/mesa.sh system -- cargo test --release --test pool   # the installed lavapipe
#   scripts/mesa.sh 25 -- cargo test --release --test pool       # Debian bookworm-backports Mesa 25
#   scripts/mesa.sh swiftshader -- cargo test --release --test pool   # Google's SwiftShader
#   eval "$(scripts/mesa.sh 25)"                                 # export the variables into this shell
#
# `25` downloads mesa-vulkan-drivers from Debian bookworm-backports with a private
# apt configuration (its own package lists and cache; `apt-get download` installs nothing, and
# neither the system's apt state nor its driver changes), unpacks it with `dpkg-deb -x` into
# $DRNET_MESA_DIR/<version> (default target/mesa/25) and points the Vulkan loader at a copy of the
# package's lvp_icd.json whose library_path names the unpacked libvulkan_lvp.so (relative to the
# ICD file, so the folder can be moved). A later call reuses
# the unpacked driver. It needs a Debian 12 (bookworm) system with its Mesa's dependencies
# installed (scripts/setup.sh installs Debian's mesa-vulkan-drivers, which brings them; its
# libvulkan_lvp.so resolves every symbol against them, bookworm's libdrm 2.4.114 included, so the
# drnet-wgpu binary can load the same copy without this script: src/gpu/driver.rs).
# MESA_BACKPORTS_VERSION=25.0.7-2~bpo12+1 asks for that exact package version (the default is
# what bookworm-backports has now, which must be a 25.x).
#
# `system` selects the installed lavapipe (Debian 12: Mesa 22.3.6) as the only Vulkan driver.
#
# `swiftshader` selects SwiftShader, Google's CPU Vulkan driver (not Mesa: its own compiler,
# Subzero; 4-lane subgroups), which Debian's chromium package installs beside the browser
# (/usr/lib/chromium/vk_swiftshader_icd.json; `apt-get install chromium`).
#
# Either way the command runs with VK_ICD_FILENAMES / VK_DRIVER_FILES naming that driver's ICD
# file alone, so no other driver on the machine is picked by mistake, and with a Mesa shader
# cache of its own (MESA_SHADER_CACHE_DIR, unless set: target/mesa/cache/<driver>-<vector width>). Any failure (no network,
# the package gone from backports, a different major version) stops with an error: nothing is
# skipped silently.
set -euo pipefail

die() { echo "mesa.sh: $*" >&2; exit 1; }

usage() {
    sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
}

[ $# -ge 1 ] || usage
which="$1"
shift
if [ $# -gt 0 ]; then
    [ "$1" = "--" ] || usage
    shift
fi

root="$(cd "$(dirname "$0")/.." && pwd)"

system_icd() {
    local f
    for f in /usr/share/vulkan/icd.d/lvp_icd.*.json /etc/vulkan/icd.d/lvp_icd.*.json \
             /usr/share/vulkan/icd.d/lvp_icd.json; do
        if [ -f "$f" ]; then echo "$f"; return 0; fi
    done
    return 1
}

# Writes $1/lvp_icd.json: the unpacked package's ICD file naming the unpacked library by a path
# relative to the ICD file (the Vulkan loader resolves it so), so the folder still works after it
# is moved or copied (a clone moved with its target/). Rewritten when an older copy named an
# absolute path.
write_icd() {
    local dir="$1" unpacked="$1/root"
    local lib
    lib="$(cd "$unpacked" && find . -name libvulkan_lvp.so | head -n 1)"
    [ -n "$lib" ] || die "no libvulkan_lvp.so in the unpacked packages"
    lib="root/${lib#./}"
    if [ -f "$dir/lvp_icd.json" ] && grep -q "\"library_path\": \"$lib\"" "$dir/lvp_icd.json"; then return 0; fi
    local icd_in
    icd_in="$(find "$unpacked" -name 'lvp_icd*.json' | head -n 1)"
    [ -n "$icd_in" ] || die "no lvp_icd.json in the unpacked packages"
    sed "s|\"library_path\": *\"[^\"]*\"|\"library_path\": \"$lib\"|" "$icd_in" >"$dir/lvp_icd.json.tmp"
    grep -q "\"library_path\": \"$lib\"" "$dir/lvp_icd.json.tmp" || die "could not rewrite library_path in $icd_in"
    mv "$dir/lvp_icd.json.tmp" "$dir/lvp_icd.json"
}

# Downloads and unpacks the backports driver into $1 (once); prints nothing.
unpack_backports() {
    local dir="$1" apt="$1/apt" debs="$1/debs" unpacked="$1/root"
    if [ -f "$dir/ok" ]; then write_icd "$dir"; return 0; fi
    command -v apt-get >/dev/null && command -v dpkg-deb >/dev/null \
        || die "needs apt-get and dpkg-deb (a Debian 12 system)"
    rm -rf "$dir"
    mkdir -p "$apt/lists/partial" "$apt/cache/archives/partial" "$debs" "$unpacked"
    local keyring=/usr/share/keyrings/debian-archive-keyring.gpg
    [ -f "$keyring" ] || die "$keyring missing (apt-get install debian-archive-keyring)"
    echo "deb [signed-by=$keyring] http://deb.debian.org/debian bookworm-backports main" \
        >"$apt/sources.list"
    local opts=(
        -o "Dir::Etc::SourceList=$apt/sources.list" -o "Dir::Etc::SourceParts=$apt/none"
        -o "Dir::State::Lists=$apt/lists" -o "Dir::Cache=$apt/cache"
        -o "APT::Sandbox::User=$(id -un)" -q
    )
    echo "mesa.sh: fetching bookworm-backports package lists" >&2
    apt-get "${opts[@]}" update >"$apt/update.log" 2>&1 \
        || { cat "$apt/update.log" >&2; die "apt-get update of bookworm-backports failed"; }
    local want="mesa-vulkan-drivers/bookworm-backports"
    if [ -n "${MESA_BACKPORTS_VERSION:-}" ]; then want="mesa-vulkan-drivers=$MESA_BACKPORTS_VERSION"; fi
    (cd "$debs" && apt-get "${opts[@]}" download "$want") >&2 \
        || die "apt-get download $want failed"
    local deb
    for deb in "$debs"/*.deb; do dpkg-deb -x "$deb" "$unpacked"; done
    local version
    version="$(dpkg-deb -f "$debs"/mesa-vulkan-drivers_*.deb Version)"
    case "$version" in
        25.*) ;;
        *) die "bookworm-backports has mesa-vulkan-drivers $version, not a 25.x (set MESA_BACKPORTS_VERSION)" ;;
    esac
    write_icd "$dir"
    echo "$version" >"$dir/version"
    touch "$dir/ok"
    echo "mesa.sh: Mesa $version lavapipe unpacked in $dir" >&2
}

case "$which" in
    system)
        icd="$(system_icd)" || die "no installed lavapipe ICD file (apt-get install mesa-vulkan-drivers)"
        exports=("VK_ICD_FILENAMES=$icd" "VK_DRIVER_FILES=$icd")
        label="installed lavapipe ($icd)"
        ;;
    25)
        dir="${DRNET_MESA_DIR:-$root/target/mesa}/25"
        unpack_backports "$dir"
        exports=("VK_ICD_FILENAMES=$dir/lvp_icd.json" "VK_DRIVER_FILES=$dir/lvp_icd.json")
        label="Mesa $(cat "$dir/version") lavapipe from bookworm-backports ($dir)"
        ;;
    swiftshader)
        icd=/usr/lib/chromium/vk_swiftshader_icd.json
        [ -f "$icd" ] || die "no $icd: SwiftShader comes with Debian's chromium (apt-get install chromium)"
        exports=("VK_ICD_FILENAMES=$icd" "VK_DRIVER_FILES=$icd")
        label="SwiftShader from Debian's chromium ($icd)"
        ;;
    -h|--help) usage ;;
    *) die "unknown driver '$which' (system, 25 or swiftshader)" ;;
esac

# A shader cache of its own per driver and vector width: Mesa's llvmpipe reuses machine code
# compiled at another LP_NATIVE_VECTOR_WIDTH from its disk cache (its key leaves the width out),
# and a cache shared with other runs or machines is state a reproduction should not depend on.
# (Mesa 22 does not create missing parent folders: it disables its cache instead.)
if [ -z "${MESA_SHADER_CACHE_DIR:-}" ]; then
    cache="${DRNET_MESA_DIR:-$root/target/mesa}/cache/$which-${LP_NATIVE_VECTOR_WIDTH:-default}"
    mkdir -p "$cache"
    exports+=("MESA_SHADER_CACHE_DIR=$cache")
fi

if [ $# -eq 0 ]; then
    for e in "${exports[@]}"; do printf 'export %s=%q\n' "${e%%=*}" "${e#*=}"; done
    exit 0
fi
echo "mesa.sh: running on the $label: $*" >&2
exec env "${exports[@]}" "$@"
