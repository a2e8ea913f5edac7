"""The golden files of the Rust engine (drnet_tools/golden.py, tests/data/)."""
import os

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file

from drnet_tools import REPO, golden
from drnet_tools.export import load_safetensors
from drnet_tools.stereodrnet import StereoDRNetConfig, infer

DATA = os.path.join(REPO, "tests", "data")
NAMES = [c["name"] for c in golden.CASES]


@pytest.mark.parametrize("case", golden.CASES, ids=NAMES)
def test_golden_regenerates_bit_identically(tmp_path, case):
    golden.generate(case, str(tmp_path), verbose=False)
    for kind in ("weights", "golden"):
        name = f"{case['name']}.{kind}.safetensors"
        with open(os.path.join(DATA, name), "rb") as f:
            committed = f.read()
        assert (tmp_path / name).read_bytes() == committed, name


@pytest.mark.parametrize("case", golden.CASES, ids=NAMES)
def test_golden_contents(case):
    g = os.path.join(DATA, f"{case['name']}.golden.safetensors")
    with safe_open(g, "pt") as f:
        meta = f.metadata()
    t = load_file(g)
    cfg = StereoDRNetConfig.from_json(meta["config"])
    h, w = case["height"], case["width"]
    ph, pw = int(meta["padded_height"]), int(meta["padded_width"])
    assert (int(meta["height"]), int(meta["width"])) == (h, w)
    assert t["left"].shape == (3, h, w) and t["right"].shape == (3, h, w)
    assert 0 <= float(t["left"].min()) and float(t["left"].max()) <= 1
    assert t["left"].std() > 0.05  # textured, not flat
    assert t["features_left"].shape == (32, ph // 4, pw // 4)
    assert t["cost_volume"].shape == (64, cfg.maxdisp // 4, ph // 4, pw // 4)
    for k in ("disp1", "disp2", "disp3"):
        assert t[k].shape == (2, h, w)
    assert ("disp_refined" in t) == cfg.refinement
    if cfg.refinement:
        assert t["disp_refined"].shape == (1, h, w) and t["occlusion"].shape == (1, h, w)
    assert all(v.dtype == torch.float32 for v in t.values())
    # the f16 weight file reloaded in a float32 model reproduces the float64 golden
    wcfg, model = load_safetensors(os.path.join(DATA, meta["weights"]))
    assert wcfg == cfg
    torch.set_num_threads(1)
    with torch.no_grad():
        out = infer(model, t["left"][None], t["right"][None], return_intermediates=True)
    for k, v in t.items():
        if k in out:
            err = float((out[k][0] - v).abs().max())
            assert err < 1e-3 * max(1.0, float(v.abs().max())), (k, err)


def test_golden_total_size():
    total = sum(os.path.getsize(os.path.join(DATA, f)) for f in os.listdir(DATA)
                if f.endswith(".safetensors"))
    assert total < 14e6
