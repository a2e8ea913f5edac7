#!/usr/bin/env bash
# The paper's reconstruction experiment (docs/reconstruction.md): a synthetic stereo video of the
# furnished room with exact ground truth, OpenCV SGBM's disparity on it, the network's (once per
# frame, cached), and every fusion configuration at the ground-truth poses and with ICP tracking,
# scored against the ground truth.
#
#   scripts/experiment.sh [OUT] [FRAMES] [WIDTH] [HEIGHT]      (default: out/experiment 30 384 288)
#
# The defaults are the run in docs/reconstruction.md. On lavapipe (2 cores, other jobs running) it
# took 14-16 minutes: the network 20 s a frame (cached in OUT/network/ for a second run), the 16
# fusion runs 10-24 s each. Outputs: OUT/results.md (the tables), results.json, meshes.png (the
# figure, docs/reconstruction.png), meshes/*.ply, previews/*.png; the sequence in OUT/seq.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/experiment}
frames=${2:-30}
width=${3:-384}
height=${4:-288}

cargo build --release --locked --example synth_stereo --example reconstruction_experiment
# baseline 0.2 m at fx 315 px (384 wide): the room's 1.1-4.3 m give 15-57 px, under the 64 px
# the default weights (maxdisp 96) answer best
./target/release/examples/synth_stereo "$out/seq" --frames "$frames" --width "$width" --height "$height" --baseline 0.2 --sweep 40
if python3 -c "import cv2" 2>/dev/null; then
    python3 weights-tools/sgbm_sequence.py "$out/seq" --num-disp 64
else
    echo "OpenCV (pip install opencv-python-headless) not found: no SGBM row" >&2
fi
./target/release/examples/reconstruction_experiment "$out/seq" --out "$out" --depth-max 3.0
