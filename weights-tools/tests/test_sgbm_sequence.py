"""sgbm_sequence.py on a seeded two-frame folder with a known constant disparity: one PFM per
pair, the left image's size, the matched pixels at the disparity, the unmatched ones inf."""
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from drnet_tools.datasets import read_pfm

pytest.importorskip("cv2")

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "sgbm_sequence.py")


def test_sgbm_sequence_writes_the_disparity_of_each_pair(tmp_path):
    rng = np.random.default_rng(3)
    d = 8
    for sub in ("left", "right"):
        (tmp_path / sub).mkdir()
    for name in ("000000.png", "000001.png"):
        # a blurred random texture; the left view's column x is the right view's x - d
        tex = rng.integers(0, 256, size=(48, 96 + d, 3)).astype(np.float32)
        tex = (tex + np.roll(tex, 1, axis=0) + np.roll(tex, 1, axis=1)) / 3
        tex = tex.astype(np.uint8)
        Image.fromarray(tex[:, :-d]).save(tmp_path / "left" / name)
        Image.fromarray(tex[:, d:]).save(tmp_path / "right" / name)
    subprocess.run([sys.executable, SCRIPT, str(tmp_path), "--num-disp", "32"], check=True, capture_output=True)
    for name in ("000000", "000001"):
        disp = read_pfm(str(tmp_path / "sgbm" / f"{name}.pfm"))
        assert disp.shape == (48, 96)
        finite = np.isfinite(disp)
        assert np.all(np.isinf(disp[~finite]) & (disp[~finite] > 0))
        # the left edge has no match in the right view (and SGBM's numDisparities margin)
        assert finite[:, 40:].mean() > 0.9
        assert np.abs(disp[finite] - d).max() < 1.0, np.unique(disp[finite])
