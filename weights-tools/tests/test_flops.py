"""Multiply-accumulate counts (drnet_tools/flops.py)."""
from drnet_tools.flops import count_macs
from drnet_tools.stereodrnet import StereoDRNetConfig


def test_flops_960x540():
    r = count_macs(StereoDRNetConfig(), 960, 540)
    t = r["totals"]
    assert t["padded"] == "960x544"
    assert abs(t["feature_2d"] - 284.52) < 0.05
    assert abs(t["filter_3d"] - 284.27) < 0.05
    assert abs(t["refine_2d"] - 58.66) < 0.05
    assert abs(t["total"] - (t["unrefined"] + t["refine_2d"])) < 1e-6
    # one hand-checked layer: conv37 = 64 * 27 MACs per output, 32 x 48 x 136 x 240 outputs
    conv37 = next(l for l in r["layers"] if l["name"] == "filter.conv37.conv")
    assert abs(conv37["gmac"] - 32 * 48 * 136 * 240 * 64 * 27 / 1e9) < 1e-9
    feat = next(l for l in r["layers"] if l["name"] == "feature.conv2.conv")
    assert feat["calls"] == 2


def test_flops_unrefined_and_skip():
    a = count_macs(StereoDRNetConfig(refinement=False), 960, 540)["totals"]
    b = count_macs(StereoDRNetConfig(refinement=False), 960, 540, skip_early_heads=True)
    assert a["refine_2d"] == 0
    assert abs(a["total"] - b["totals"]["total"] - 2 * 2.707) < 0.01
