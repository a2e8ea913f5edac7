"""Writes docs/sample.png for the README: the bundled sample pair and the colour-mapped
disparity `drnet-wgpu infer` wrote for it.

    ./target/release/drnet-wgpu infer samples/left.png samples/right.png --out out --color-range 2 32
    python3 weights-tools/make_figure.py out/left_disp_color.png

(a fixed colour range over the sample's true disparities, 3.6-30 px, so that a few outliers
do not compress the map)
"""
import os
import sys

from PIL import Image

from drnet_tools import REPO


def main():
    disp = Image.open(sys.argv[1] if len(sys.argv) > 1 else os.path.join(REPO, "out", "left_disp_color.png"))
    tiles = [Image.open(os.path.join(REPO, "samples", n)).convert("RGB") for n in ("left.png", "right.png")]
    tiles.append(disp.convert("RGB"))
    w, h = tiles[0].size
    gap = 6
    fig = Image.new("RGB", (3 * w + 2 * gap, h), (255, 255, 255))
    for i, t in enumerate(tiles):
        fig.paste(t.resize((w, h)), (i * (w + gap), 0))
    fig.save(os.path.join(REPO, "docs", "sample.png"), optimize=True)


if __name__ == "__main__":
    main()
