"""Writes samples/left.png and samples/right.png: the Middlebury 2014 Motorcycle pair that
scikit-image ships, downscaled by 2 (area-averaged) to 370 x 250."""
import os

import numpy as np
import skimage.data
from PIL import Image
from skimage.transform import resize

from drnet_tools import REPO


def main():
    left, right, _ = skimage.data.stereo_motorcycle()
    h, w = left.shape[:2]
    for name, im in (("left", left), ("right", right)):
        small = (resize(im, (h // 2, w // 2), anti_aliasing=True) * 255).round().astype(np.uint8)
        Image.fromarray(small).save(os.path.join(REPO, "samples", f"{name}.png"), optimize=True)


if __name__ == "__main__":
    main()
