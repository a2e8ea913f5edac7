"""OpenCV StereoSGBM on every pair of a stereo video folder (what `drnet-wgpu reconstruct` reads),
for the reconstruction experiment's SGBM row: writes SEQ/sgbm/NAME.pfm, the left disparity in
pixels with the pixels SGBM leaves invalid as inf (not fused; no hole filling).

    python3 weights-tools/sgbm_sequence.py SEQ [--num-disp 64] [--block 5]

The matcher and its parameters are `drnet_tools.evaluation.sgbm` (the model card's SGBM: block 5,
P1/P2 = 8/32 x 3 x 5^2, 3-way mode, uniqueness 10, speckle filter 100 / 2).
"""
import argparse
import os

import numpy as np
from PIL import Image

from drnet_tools.datasets import write_pfm
from drnet_tools.evaluation import sgbm


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("seq")
    ap.add_argument("--num-disp", type=int, default=64, help="disparity range (rounded up to a multiple of 16)")
    ap.add_argument("--block", type=int, default=5)
    a = ap.parse_args()
    names = sorted(n for n in os.listdir(os.path.join(a.seq, "left")) if n.lower().endswith((".png", ".jpg", ".jpeg")))
    out = os.path.join(a.seq, "sgbm")
    os.makedirs(out, exist_ok=True)
    valid_share = []
    for n in names:
        left = np.asarray(Image.open(os.path.join(a.seq, "left", n)).convert("RGB"), dtype=np.float32) / 255.0
        right = np.asarray(Image.open(os.path.join(a.seq, "right", n)).convert("RGB"), dtype=np.float32) / 255.0
        filled, valid = sgbm(left, right, num_disp=a.num_disp, block=a.block)
        d = np.where(valid & (filled > 0), filled, np.inf).astype(np.float32)
        write_pfm(os.path.join(out, os.path.splitext(n)[0] + ".pfm"), d)
        valid_share.append(float(np.isfinite(d).mean()))
    print(f"{out}: {len(names)} frames, {100 * np.mean(valid_share):.1f} % of the pixels valid")


if __name__ == "__main__":
    main()
