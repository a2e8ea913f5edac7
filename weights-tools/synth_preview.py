"""Generate a few synthetic scenes (drnet_tools/synth.py) and report their disparity range and
occlusion; with --out, write each as a PNG (left | right over the left | right disparities,
jet colour map, occluded pixels black).

    python3 weights-tools/synth_preview.py --out DIR --count 8
"""
import argparse
import os
import time

import cv2
import numpy as np

from drnet_tools import synth


def colour(disp, maxdisp):
    return cv2.applyColorMap((disp / maxdisp * 255).astype(np.uint8), cv2.COLORMAP_JET)


def main(argv=None):
    p = argparse.ArgumentParser(description="preview synthetic stereo scenes")
    p.add_argument("--out", default=None, help="folder for PNG previews")
    p.add_argument("--count", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--height", type=int, default=256)
    p.add_argument("--width", type=int, default=512)
    p.add_argument("--maxdisp", type=float, default=192)
    a = p.parse_args(argv)
    synth._photos()  # load the texture photographs before the first timing
    for i in range(a.count):
        t = time.time()
        s = synth.generate(a.seed + i, a.height, a.width, a.maxdisp)
        dt = time.time() - t
        print(f"seed {a.seed + i}: {dt * 1000:.0f} ms, disp {s['disp_left'].min():.1f}..{s['disp_left'].max():.1f}, "
              f"occluded {s['occ_left'].mean() * 100:.1f} %")
        if a.out:
            os.makedirs(a.out, exist_ok=True)
            dv = colour(s["disp_left"], a.maxdisp)
            dv[s["occ_left"]] = 0
            top = np.concatenate([s["left"], s["right"]], 1)[:, :, ::-1] * 255
            bot = np.concatenate([dv, colour(s["disp_right"], a.maxdisp)], 1)
            cv2.imwrite(os.path.join(a.out, f"pair_{a.seed + i:05d}.png"),
                        np.concatenate([top.astype(np.uint8), bot], 0))


if __name__ == "__main__":
    main()
