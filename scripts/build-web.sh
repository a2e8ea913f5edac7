#!/usr/bin/env bash
# Builds the web page (web/): the engine for wasm32-unknown-unknown on the browser's WebGPU,
# its JavaScript bindings, and a static site in web/dist (index.html, main.js, pkg/, the
# default weights and the sample pair). Serve that folder over http and open it in a
# browser with WebGPU (scripts/web.sh builds and serves it).
#
# rustup's wasm32 target cannot be fetched everywhere, so std is built for wasm32 from
# source with Debian 12's Rust for the web (rustc-web, cargo-web, rust-web-src: installed
# here when missing; `-Zbuild-std` through RUSTC_BOOTSTRAP=1), linked with the rust-lld of an
# installed rustup toolchain or Debian's lld. wasm-bindgen-cli is installed into
# target/web/tools from crates.io at the version of the wasm-bindgen crate in Cargo.lock
# (they must match). The build goes to target/web.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$PWD"
# shellcheck source=setup.sh
. scripts/setup.sh

die() { echo "build-web: $*" >&2; exit 1; }

debian_rust=(/usr/bin/rustc /usr/bin/cargo /usr/lib/rustlib/src/rust/library/Cargo.lock)
missing=0
for f in "${debian_rust[@]}"; do [ -e "$f" ] || missing=1; done
if [ "$missing" = 1 ] || ! /usr/bin/rustc --version 2>/dev/null | grep -q '^rustc 1\.'; then
    echo "build-web: installing Debian's Rust for the web (rustc-web, cargo-web, rust-web-src)"
    sudo_if_needed apt-get update -qq
    DEBIAN_FRONTEND=noninteractive sudo_if_needed apt-get install -y -qq rustc-web cargo-web rust-web-src >/dev/null
fi

# a wasm linker: rustup's rust-lld, else Debian's wasm-ld (package lld)
lld="$(ls "${RUSTUP_HOME:-$HOME/.rustup}"/toolchains/*/lib/rustlib/x86_64-unknown-linux-gnu/bin/rust-lld 2>/dev/null | head -n 1 || true)"
if [ -z "$lld" ]; then
    if ! command -v wasm-ld >/dev/null 2>&1; then
        echo "build-web: installing lld (wasm-ld)"
        DEBIAN_FRONTEND=noninteractive sudo_if_needed apt-get install -y -qq lld >/dev/null
    fi
    lld="$(command -v wasm-ld)" || die "no wasm linker (rust-lld or wasm-ld)"
fi

# wasm-bindgen-cli at the lock file's wasm-bindgen version (only the wasm-bindgen binary, no
# TLS stack: it downloads nothing)
version="$(awk '/^name = "wasm-bindgen"$/ { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock)"
[ -n "$version" ] || die "no wasm-bindgen in Cargo.lock"
tools="$root/target/web/tools"
bindgen="$tools/bin/wasm-bindgen"
if ! "$bindgen" --version 2>/dev/null | grep -qx "wasm-bindgen $version"; then
    echo "build-web: installing wasm-bindgen-cli $version into $tools"
    cargo install --quiet wasm-bindgen-cli --version "$version" --no-default-features --bin wasm-bindgen --root "$tools"
fi

echo "build-web: building drnet-web for wasm32-unknown-unknown (std from source the first time)"
# Debian's cargo and rustc together (a rustup proxy earlier on PATH would pick its own)
env -u RUSTUP_TOOLCHAIN PATH="/usr/bin:/bin" RUSTC=/usr/bin/rustc RUSTDOC=/usr/bin/rustdoc RUSTC_BOOTSTRAP=1 \
    CARGO_HOME="${CARGO_HOME:-$HOME/.cargo}" CARGO_TARGET_DIR="$root/target/web" \
    CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_LINKER="$lld" \
    /usr/bin/cargo build --release --locked -p drnet-web --target wasm32-unknown-unknown \
    -Zbuild-std=std,panic_abort

dist="$root/web/dist"
rm -rf "$dist"
mkdir -p "$dist/weights" "$dist/samples"
"$bindgen" --target web --no-typescript --out-dir "$dist/pkg" \
    "$root/target/web/wasm32-unknown-unknown/release/drnet_web.wasm"
cp web/index.html web/main.js "$dist/"
cp weights/drnet-default.safetensors "$dist/weights/"
cp samples/left.png samples/right.png "$dist/samples/"
echo "build-web: the page is in web/dist ($(du -sh "$dist" | cut -f1)); serve it: scripts/web.sh"
