"""Writes docs/fusion.png for the README: a colour frame and a depth frame of the synthetic
sequence, and the fused volume raycast from the last pose (`drnet-wgpu fuse`'s preview.png).

    cargo run --release --example synth_rgbd -- seq
    ./target/release/drnet-wgpu fuse seq --voxel 0.002 --truncation 0.008 --depth-max 3 --out fused
    python3 weights-tools/make_fusion_figure.py seq fused

(the colour and depth tiles are the sequence's last frame, the pose the preview is raycast from)
"""
import os
import sys

import numpy as np
from PIL import Image

from drnet_tools import REPO


def last_entry(list_file):
    entries = [l.split() for l in open(list_file) if l.strip() and not l.startswith("#")]
    return entries[-1][1]


def main():
    seq, fused = sys.argv[1], sys.argv[2]
    rgb = Image.open(os.path.join(seq, last_entry(os.path.join(seq, "rgb.txt")))).convert("RGB")
    depth = np.asarray(Image.open(os.path.join(seq, last_entry(os.path.join(seq, "depth.txt"))))).astype(np.float32)
    valid = depth > 0
    lo, hi = np.percentile(depth[valid], [1, 99]) if valid.any() else (0.0, 1.0)
    t = np.clip((depth - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    # near = warm, far = cool; no depth = black
    grey = np.stack([1.0 - 0.7 * t, 0.55 - 0.25 * t, 0.25 + 0.65 * t], axis=-1)
    grey[~valid] = 0.0
    depth_img = Image.fromarray((grey * 255).astype(np.uint8))
    preview = Image.open(os.path.join(fused, "preview.png")).convert("RGB")
    tiles = [rgb, depth_img, preview]
    w, h = tiles[0].size
    gap = 6
    fig = Image.new("RGB", (3 * w + 2 * gap, h), (255, 255, 255))
    for i, tile in enumerate(tiles):
        fig.paste(tile.resize((w, h)), (i * (w + gap), 0))
    fig.save(os.path.join(REPO, "docs", "fusion.png"), optimize=True)


if __name__ == "__main__":
    main()
