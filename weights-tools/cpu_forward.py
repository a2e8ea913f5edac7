"""Time one forward pass of the full default StereoDRNet on the CPU and report peak memory.

    python3 weights-tools/cpu_forward.py --width 960 --height 540 --threads 2

Weights are the default PyTorch initialisation (the timing does not depend on them); the
input is a random RGB pair in [0, 1].  Prints wall time of the forward (torch.no_grad,
eval mode, via stereodrnet.infer: normalise, pad to a multiple of 32, crop) and the process'
peak resident set size (resource.getrusage ru_maxrss).
"""
import argparse
import json
import resource
import time

import torch

from drnet_tools.stereodrnet import StereoDRNet, StereoDRNetConfig, infer


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--height", type=int, default=540)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--config", default=None, help="config JSON overriding the defaults")
    ap.add_argument("--skip-early-heads", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = StereoDRNetConfig.from_json(args.config) if args.config else StereoDRNetConfig()  # unset keys: defaults
    torch.manual_seed(0)
    model = StereoDRNet(cfg).eval()
    left = torch.rand(1, 3, args.height, args.width)
    right = torch.rand(1, 3, args.height, args.width)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with torch.no_grad():
        out = infer(model, left, right, skip_early_heads=args.skip_early_heads)
    dt = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({
        "input": f"{args.width}x{args.height}", "threads": args.threads,
        "config": cfg.to_dict(), "skip_early_heads": args.skip_early_heads,
        "outputs": {k: list(v.shape) for k, v in out.items()},
        "forward_s": round(dt, 2), "peak_rss_mib_before_forward": round(rss0 / 1024),
        "peak_rss_mib": round(rss / 1024), "torch": torch.__version__}, indent=1))


if __name__ == "__main__":
    main()
