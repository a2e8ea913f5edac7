#!/usr/bin/env bash
# The engine against PyTorch on the same machine: one weight file, one input size, the two
# forwards run one after the other (interleaved when --rounds > 1), both times and the ratio.
#
#   scripts/vs-pytorch.sh                        # 960x540, full model with refinement, 2 rounds
#   scripts/vs-pytorch.sh --width 640 --height 480 --rounds 1 --unrefined
#   DRNET_ADAPTER=cpu scripts/mesa.sh 25 -- scripts/vs-pytorch.sh   # the engine on Mesa 25
#
# The weights are PyTorch's default initialisation under seed 0 at maxdisp 192 (the timing
# does not depend on them), written by the first PyTorch run (weights-tools/cpu_forward.py
# --save-weights) to target/vs-pytorch/seeded-<model>.safetensors (f32) and read from there by
# both sides: PyTorch (weights-tools/cpu_forward.py --weights FILE --threads T --warmup 1) and
# the engine (drnet-wgpu bench --weights FILE --runs 1 --warmup 1, the release build in target/release,
# built first if missing). Each side's time is its timed forward after one untimed one; the CPU
# time (user + system, /usr/bin/time) is the whole process's, warm-up and start-up included.
# The ratio is the engine's time over PyTorch's: below 1 the engine is faster. With more than
# one round the ratio of the medians is printed too. Other jobs on the machine slow either
# side: the 1-minute load average is printed before every run.
#
# Options: --width W --height H (default 960x540), --threads T (PyTorch's, default 2; lavapipe
# uses every core), --rounds N (default 2), --unrefined, --out DIR (default target/vs-pytorch:
# the weight file, each run's JSON and log). Needs python3 with torch and safetensors.
set -euo pipefail
cd "$(dirname "$0")/.."

width=960 height=540 threads=2 rounds=2 refined=1 out=target/vs-pytorch
while [ $# -gt 0 ]; do
    case "$1" in
        --width) width="$2"; shift 2 ;;
        --height) height="$2"; shift 2 ;;
        --threads) threads="$2"; shift 2 ;;
        --rounds) rounds="$2"; shift 2 ;;
        --unrefined) refined=0; shift ;;
        --out) out="$2"; shift 2 ;;
        -h|--help) sed -n '2,22p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "vs-pytorch: unknown option '$1' (see --help)" >&2; exit 2 ;;
    esac
done
for v in "$width" "$height" "$threads" "$rounds"; do
    [[ "$v" =~ ^[1-9][0-9]*$ ]] || { echo "vs-pytorch: '$v' is not a positive integer" >&2; exit 2; }
done
python3 -c "import torch, safetensors" 2>/dev/null || { echo "vs-pytorch: needs python3 with torch and safetensors (pip install -r weights-tools/requirements.txt)" >&2; exit 1; }
[ -x /usr/bin/time ] || { echo "vs-pytorch: needs /usr/bin/time (apt-get install time)" >&2; exit 1; }

export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/drnet-xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR" "$out"
bin=target/release/drnet-wgpu
[ -x "$bin" ] || cargo build --release --locked
cfg_json="{\"refinement\": $([ "$refined" = 1 ] && echo true || echo false)}"
name=$([ "$refined" = 1 ] && echo refined || echo unrefined)
weights="$out/seeded-$name.safetensors"
load() { cut -d' ' -f1 /proc/loadavg; }
py_times=() rs_times=()
for r in $(seq 1 "$rounds"); do
    echo "round $r/$rounds: PyTorch (load $(load))"
    # the first PyTorch run writes the weight file if it is not there yet
    if [ -s "$weights" ]; then model=(--weights "$weights"); else model=(--config "$cfg_json" --save-weights "$weights"); fi
    /usr/bin/time -f '%e %U %S' -o "$out/py-$r.time" \
        python3 weights-tools/cpu_forward.py "${model[@]}" --width "$width" --height "$height" \
        --threads "$threads" --warmup 1 > "$out/py-$r.json"
    py=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['forward_s'])" "$out/py-$r.json")
    read -r _ pu ps < "$out/py-$r.time"
    echo "  PyTorch forward $py s; process CPU $(echo "$pu + $ps" | bc) s"
    echo "round $r/$rounds: drnet-wgpu bench (load $(load))"
    /usr/bin/time -f '%e %U %S' -o "$out/rs-$r.time" \
        "$bin" bench --weights "$weights" --width "$width" --height "$height" --runs 1 --warmup 1 \
        --json "$out/rs-$r.json" > "$out/rs-$r.log" 2>&1 || { cat "$out/rs-$r.log" >&2; exit 1; }
    rs=$(python3 -c "import json,sys; print(round(json.load(open(sys.argv[1]))['total_ms'] / 1e3, 2))" "$out/rs-$r.json")
    read -r _ ru rsys < "$out/rs-$r.time"
    echo "  drnet-wgpu $rs s; process CPU $(echo "$ru + $rsys" | bc) s"
    echo "  ratio (drnet-wgpu / PyTorch): $(python3 -c "print(f'{$rs / $py:.2f}')")"
    py_times+=("$py") rs_times+=("$rs")
done
adapter=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['adapter_description'])" "$out/rs-1.json")
torch_v=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['torch'])" "$out/py-1.json")
python3 - "$width" "$height" "$name" "$threads" "$torch_v" "$adapter" "${py_times[*]}" "${rs_times[*]}" <<'EOF'
import statistics, sys
w, h, name, threads, torch_v, adapter = sys.argv[1:7]
py = [float(v) for v in sys.argv[7].split()]
rs = [float(v) for v in sys.argv[8].split()]
print(f"{w}x{h}, {name}, maxdisp 192, the same seeded weights")
print(f"PyTorch {torch_v} CPU ({threads} threads): " + ", ".join(f"{v:.2f}" for v in py) + " s")
print(f"drnet-wgpu bench ({adapter}): " + ", ".join(f"{v:.2f}" for v in rs) + " s")
mp, mr = statistics.median(py), statistics.median(rs)
print(f"ratio drnet-wgpu / PyTorch: {mr / mp:.2f} (medians {mr:.2f} s / {mp:.2f} s)")
EOF
