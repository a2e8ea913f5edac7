"""Multiply-accumulates of StereoDRNet, in total and layer by layer (conventions in
drnet_tools/flops.py).

    python3 weights-tools/flops.py                          # 960x540, default config
    python3 weights-tools/flops.py --width 960 --height 540 --config '{"refinement": false}'
    python3 weights-tools/flops.py --layers                 # per-layer table
"""
import argparse
import json

from drnet_tools.flops import count_macs, format_table
from drnet_tools.stereodrnet import StereoDRNetConfig


def main(argv=None):
    ap = argparse.ArgumentParser(description="count StereoDRNet multiply-accumulates")
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--height", type=int, default=540)
    ap.add_argument("--config", default=None, help="config JSON overriding the defaults")
    ap.add_argument("--layers", action="store_true", help="print the per-layer table")
    ap.add_argument("--skip-early-heads", action="store_true", help="heads 1, 2 skipped")
    ap.add_argument("--json", action="store_true", help="print JSON")
    args = ap.parse_args(argv)
    cfg = StereoDRNetConfig.from_json(args.config) if args.config else StereoDRNetConfig()  # unset keys: defaults
    res = count_macs(cfg, args.width, args.height, args.skip_early_heads)
    if args.json:
        print(json.dumps(res if args.layers else res["totals"], indent=1))
    elif args.layers:
        print(format_table(res))
    else:
        for k, v in res["totals"].items():
            print(f"{k:28s} {v:.2f}" if isinstance(v, float) else f"{k:28s} {v}")


if __name__ == "__main__":
    main()
