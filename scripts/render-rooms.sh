#!/usr/bin/env bash
# Renders a training set of synthetic rooms for `train.py --room-mix P --room-root OUT`: COUNT
# rooms drawn from seeds FIRST .. FIRST + COUNT - 1 (drnet_synthetic::random_room), FRAMES views
# each along a 120-degree arc, at two image sizes and three baselines in turn, so that the
# disparities spread over about 5-92 px (under the default weights' maxdisp of 96).
#
#   scripts/render-rooms.sh [OUT] [COUNT] [FIRST] [FRAMES]   (default: out/rooms 200 10000 4)
#
# The seeds the experiment holds out (scripts/experiment.sh: 0, the bundled room; 101, on which
# the fusion thresholds were chosen; 102, 201, 202) lie below 10000: keep FIRST at or above it.
# One room of 4 frames takes about 1.5 s; a room already rendered is skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/rooms}
count=${2:-200}
first=${3:-10000}
frames=${4:-4}
if [ "$first" -lt 10000 ]; then
    echo "render-rooms: FIRST must be at least 10000 (the seeds below are held out)" >&2
    exit 2
fi
cargo build --release --locked --example synth_stereo
mkdir -p "$out"
sizes=("320 240" "384 288")
# per size: baselines (m) whose nearest surfaces (about 0.75 m) stay under 90 px
base320=(0.15 0.2 0.25)
base384=(0.1 0.15 0.2)
for ((i = 0; i < count; i++)); do
    seed=$((first + i))
    dir="$out/room-$seed"
    [ -f "$dir/synthetic.json" ] && continue
    read -r w h <<<"${sizes[$((i % 2))]}"
    if [ "$w" = 320 ]; then b=${base320[$(((i / 2) % 3))]}; else b=${base384[$(((i / 2) % 3))]}; fi
    ./target/release/examples/synth_stereo "$dir" --frames "$frames" --width "$w" --height "$h" \
        --baseline "$b" --sweep 120 --seed "$seed" >/dev/null
    printf '\rrender-rooms: %d / %d' "$((i + 1))" "$count"
done
echo
echo "render-rooms: $count rooms in $out"
