"""Time one forward pass of the full default StereoDRNet on the CPU and report peak memory.

    python3 weights-tools/cpu_forward.py --width 960 --height 540 --threads 2

Weights are the default PyTorch initialisation under seed 0 (the timing does not depend on
them), or a weight file's with --weights; --save-weights FILE writes the weights it runs
(f32, export.py's format) so that `drnet-wgpu bench --weights FILE` times the same model
(scripts/vs-pytorch.sh does both).  The input is a random RGB pair in [0, 1].  Prints wall
time of the forward (torch.no_grad, eval mode, via stereodrnet.infer: normalise, pad to a
multiple of 32, crop), after --warmup untimed forwards, and the process' peak resident set
size (resource.getrusage ru_maxrss).
"""
import argparse
import json
import resource
import time

import torch

from drnet_tools.export import export_model, load_safetensors
from drnet_tools.stereodrnet import StereoDRNet, StereoDRNetConfig, infer


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--height", type=int, default=540)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--config", default=None, help="config JSON overriding the defaults")
    ap.add_argument("--skip-early-heads", action="store_true")
    ap.add_argument("--weights", default=None, help="run this weight file's model (its config)")
    ap.add_argument("--save-weights", default=None, metavar="FILE",
                    help="write the weights of the model that runs (f32) to FILE")
    ap.add_argument("--warmup", type=int, default=0, help="untimed forwards first")
    args = ap.parse_args()
    if args.weights and args.config:
        ap.error("--weights brings its own config; drop --config")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.weights:
        cfg, model = load_safetensors(args.weights)
    else:
        cfg = StereoDRNetConfig.from_json(args.config) if args.config else StereoDRNetConfig()  # unset keys: defaults
        model = StereoDRNet(cfg).eval()
    if args.save_weights:
        export_model(model, args.save_weights)
    left = torch.rand(1, 3, args.height, args.width)
    right = torch.rand(1, 3, args.height, args.width)
    for _ in range(args.warmup):
        with torch.no_grad():
            infer(model, left, right, skip_early_heads=args.skip_early_heads)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with torch.no_grad():
        out = infer(model, left, right, skip_early_heads=args.skip_early_heads)
    dt = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({
        "input": f"{args.width}x{args.height}", "threads": args.threads,
        "weights": args.weights or "default initialisation, seed 0", "warmup": args.warmup,
        "config": cfg.to_dict(), "skip_early_heads": args.skip_early_heads,
        "outputs": {k: list(v.shape) for k, v in out.items()},
        "forward_s": round(dt, 2), "peak_rss_mib_before_forward": round(rss0 / 1024),
        "peak_rss_mib": round(rss / 1024), "torch": torch.__version__}, indent=1))


if __name__ == "__main__":
    main()
