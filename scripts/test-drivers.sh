#!/usr/bin/env bash
# Runs the Rust suite on more than one Vulkan driver, one after the other:
#   system      the installed lavapipe (Debian 12: Mesa 22.3.6), 256-bit vectors (8-lane subgroups)
#   25          Debian bookworm-backports' Mesa 25 lavapipe, unpacked by scripts/mesa.sh
#   25@512      the same at LP_NATIVE_VECTOR_WIDTH=512 (16-lane subgroups); needs AVX-512, and
#               is skipped with a message on a CPU without it
#   swiftshader Google's SwiftShader (Debian's chromium package, installed here when missing;
#               not Mesa: 4-lane subgroups, so the kernels' plain variants); with --kernels in
#               CI (docs/drivers.md says what the rest would cost: each CLI run compiles every
#               shader again, SwiftShader keeping no shader cache between processes)
# Each run uses a Mesa shader cache of its own (scripts/mesa.sh), so no run reuses another's
# compiled code. Every configuration runs even when one fails; the script fails if any did.
#
#   bash scripts/test-drivers.sh                          # all three, the whole suite
#   bash scripts/test-drivers.sh 25 25@512                # some of them
#   bash scripts/test-drivers.sh --kernels system 25@512  # the kernel and network tests only
#
# --kernels runs the test binaries that put every kernel and the whole network on the driver
# ($KERNEL_TESTS below: each kernel against its CPU reference, the self-check and driver checks,
# the network against PyTorch's golden tensors and the shipped weights against the reference
# graph, the fusion kernels); it leaves out what does not depend on the driver's code generation
# (file formats, datasets, metrics, the command line end to end, soak and hostile-input runs),
# which the README's test command runs once (CI: on the default driver).
#
# It needs what scripts/setup.sh installs, plus network access to deb.debian.org for the
# backports packages (a failed download fails the script) and SPIRV-Tools (installed by
# scripts/setup.sh's install_test_tools when missing, for the SPIR-V validation in
# tests/drivers.rs).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=setup.sh
. scripts/setup.sh

install_test_tools

KERNEL_TESTS=(conv cost_conv cost_volume deconv3d elementwise image median pool regression subpixel warp
              winograd device drivers backends gpu_io model default_weights fusion_gpu fusion_stereo fusion_tracking)
# With --kernels (CI) some tests are left out where they only repeat the default driver's
# check at a high price: on every driver but the default, F(4) everywhere on the shipped
# weights (an opt-in policy), the automatic scale's choice and the scaled network (host logic
# and the resize kernel, which tests/image.rs checks on each driver, around the network's
# kernels, which default_weights_gpu_graph_equals_cpu_graph checks on each driver; 93 s for the
# first on SwiftShader; the second builds six engines at three new sizes, 288 s alone on Mesa 22
# with a cold shader cache); and on Debian's
# Mesa 22 the 3D Winograd shape and slab tests, whose kernels Mesa 22 compiles in about 270 s
# and 127 s (Mesa 25: the whole winograd test under 10 s); the network's tests still run its default 3D tiles there.
SKIP_SECONDARY=(default_weights_with_f4_everywhere_stay_within_the_bound auto_scale_in_infer scale_in_infer)
SKIP_SYSTEM=(f2x2x2_f2x4x4_and_f4x4x4_odd_channels_bias_and_tiny_volumes f2x2x2_f2x4x4_and_f4x4x4_the_cost_filter_shapes
             slabs_of_one_block_cover_a_volume)
kernels=0
selection=(--no-fail-fast)
if [ "${1:-}" = --kernels ]; then
    shift
    kernels=1
    for t in "${KERNEL_TESTS[@]}"; do selection+=(--test "$t"); done
fi
configs=("$@")
if [ ${#configs[@]} -eq 0 ]; then configs=(system 25 25@512); fi

if [[ " ${configs[*]} " == *" swiftshader "* ]] && [ ! -f /usr/lib/chromium/vk_swiftshader_icd.json ]; then
    echo "test-drivers: installing Debian's chromium for its SwiftShader Vulkan driver"
    sudo_if_needed apt-get update -qq
    DEBIAN_FRONTEND=noninteractive sudo_if_needed apt-get install -y -qq chromium >/dev/null
fi

# fetch and unpack the backports driver first, so a download failure shows before any build
for c in "${configs[@]}"; do
    case "$c" in 25|25@*) scripts/mesa.sh 25 -- true; break ;; esac
done

cargo test --release --locked "${selection[@]}" --no-run
cargo build --release --locked

has_avx512() { grep -qw avx512f /proc/cpuinfo 2>/dev/null; }

results=()
failed=0
for c in "${configs[@]}"; do
    driver="${c%@*}"
    width=""
    if [ "$c" != "$driver" ]; then width="${c#*@}"; fi
    if [ "$width" = 512 ] && ! has_avx512; then
        echo "test-drivers: $c skipped: this CPU has no AVX-512 (llvmpipe's 512-bit vectors need it)"
        results+=("$c: skipped (no AVX-512)")
        continue
    fi
    env_width=()
    if [ -n "$width" ]; then env_width=("LP_NATIVE_VECTOR_WIDTH=$width"); fi
    echo "=== test-drivers: $c"
    env "${env_width[@]}" scripts/mesa.sh "$driver" -- ./target/release/drnet-wgpu info \
        | grep -E '^  0: |^self-check' || true
    skips=()
    if [ "$kernels" = 1 ] && [ "$c" != 25 ]; then
        for t in "${SKIP_SECONDARY[@]}"; do skips+=(--skip "$t"); done
        if [ "$c" = system ]; then for t in "${SKIP_SYSTEM[@]}"; do skips+=(--skip "$t"); done; fi
        echo "test-drivers: $c leaves out ${skips[*]}"
    fi
    start=$(date +%s)
    if env "${env_width[@]}" scripts/mesa.sh "$driver" -- cargo test --release --locked "${selection[@]}" -- "${skips[@]}"; then
        results+=("$c: passed ($(( $(date +%s) - start )) s)")
    else
        results+=("$c: FAILED ($(( $(date +%s) - start )) s)")
        failed=1
    fi
done

echo "=== test-drivers: summary"
for r in "${results[@]}"; do echo "  $r"; done
exit "$failed"
