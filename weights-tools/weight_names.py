"""Print every tensor name and shape of a StereoDRNet weight file (weight_names.txt).

    python3 weights-tools/weight_names.py > weights-tools/weight_names.txt
    python3 weights-tools/weight_names.py --config '{"refinement": false}'
"""
import argparse

from drnet_tools.stereodrnet import StereoDRNet, StereoDRNetConfig, weight_names


def main(argv=None):
    ap = argparse.ArgumentParser(description="print StereoDRNet's weight names and shapes")
    ap.add_argument("--config", default=None, help="config JSON (default: the paper's)")
    args = ap.parse_args(argv)
    cfg = StereoDRNetConfig.from_json(args.config) if args.config else StereoDRNetConfig()
    lines = weight_names(cfg)
    n = sum(StereoDRNet(cfg).state_dict()[line.split()[0]].numel() for line in lines)
    print(f"# StereoDRNet weight names and shapes, config {cfg.to_json()}")
    print(f"# {len(lines)} tensors, {n} values")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
