#!/usr/bin/env bash
# The paper's reconstruction experiment (docs/reconstruction.md): a synthetic stereo video of the
# furnished room with exact ground truth, OpenCV SGBM's disparity on it, the network's (once per
# frame, cached), and every fusion configuration at the ground-truth poses and with ICP tracking,
# scored against the ground truth.
#
#   scripts/experiment.sh [OUT] [FRAMES] [WIDTH] [HEIGHT] [SEED]   (default: out/experiment 30 384 288 0)
#
# SEED picks the room (drnet_synthetic::random_room: 0 is the bundled room of
# docs/reconstruction.md, any other seed a room drawn from it), so the experiment runs on rooms
# a method was never tuned on. Extra arguments after SEED go to the experiment itself (e.g.
# --only paper,conf --confidence-mask 0.5).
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
seed=${5:-0}
shift $(( $# < 5 ? $# : 5 ))

cargo build --release --locked --example synth_stereo --example reconstruction_experiment
# baseline 0.2 m at fx 315 px (384 wide): the room's 1.1-4.3 m give 15-57 px, under the 64 px
# the default weights (maxdisp 96) answer best
if [ ! -f "$out/seq/synthetic.json" ]; then
    ./target/release/examples/synth_stereo "$out/seq" --frames "$frames" --width "$width" --height "$height" --baseline 0.2 --sweep 40 --seed "$seed"
fi
# SGBM's disparity, in the project's Python environment (weights-tools/requirements.txt has OpenCV)
# shellcheck source=python-env.sh
. scripts/python-env.sh
python_env_require weights-tools/requirements.txt
if [ ! -d "$out/seq/sgbm" ]; then
    "$DRNET_PYTHON" weights-tools/sgbm_sequence.py "$out/seq" --num-disp 64
fi
./target/release/examples/reconstruction_experiment "$out/seq" --out "$out" --depth-max 3.0 "$@"
