"""Export a StereoDRNet training checkpoint (or state_dict) to a .safetensors weight file.

    python3 weights-tools/export.py run/ckpt_latest.pt model.safetensors [--half] [--config JSON]

The format and the rules are in drnet_tools/export.py.
"""
import argparse
import os

import torch

from drnet_tools.export import clean_state_dict, export_state_dict, split_checkpoint
from drnet_tools.stereodrnet import StereoDRNetConfig


def main(argv=None):
    ap = argparse.ArgumentParser(description="StereoDRNet checkpoint -> .safetensors")
    ap.add_argument("checkpoint", help="torch.save'd state_dict or training checkpoint")
    ap.add_argument("output", help="output .safetensors path")
    ap.add_argument("--half", action="store_true", help="store tensors as f16")
    ap.add_argument("--config", default=None,
                    help="config JSON (or a path to a .json file); overrides the checkpoint's")
    args = ap.parse_args(argv)
    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    sd, cfg = split_checkpoint(ckpt)
    if args.config:
        text = args.config
        if os.path.exists(text):
            with open(text) as fh:
                text = fh.read()
        cfg = StereoDRNetConfig.from_json(text)
    if cfg is None:
        ap.error("the checkpoint carries no 'config'; pass --config JSON")
    export_state_dict(sd, cfg, args.output, half=args.half)
    n = len(clean_state_dict(sd))
    print(f"wrote {args.output}: {n} tensors, {'f16' if args.half else 'f32'}, "
          f"config {cfg.to_json()}")


if __name__ == "__main__":
    main()
