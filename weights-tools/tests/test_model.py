"""The PyTorch reference StereoDRNet (drnet_tools/stereodrnet.py)."""
import os

import pytest
import torch

import weight_names as weight_names_script
from drnet_tools import stereodrnet as sd
from drnet_tools.stereodrnet import StereoDRNet, StereoDRNetConfig, infer

torch.set_num_threads(1)

TINY = dict(feature_blocks=[1, 1, 2])


def run(cfg, h, w, **kw):
    torch.manual_seed(0)
    m = StereoDRNet(cfg).eval()
    left, right = torch.rand(1, 3, h, w), torch.rand(1, 3, h, w)
    with torch.no_grad():
        return infer(m, left, right, **kw)


@pytest.mark.parametrize("h,w,maxdisp,refinement,pooling", [
    (64, 64, 32, True, "vortex"),
    (48, 64, 32, False, "vortex"),
    (50, 70, 16, True, "vortex"),
    (64, 96, 48, True, "pyramid"),
    (33, 40, 24, False, "pyramid"),
])
def test_output_shapes(h, w, maxdisp, refinement, pooling):
    cfg = StereoDRNetConfig(maxdisp=maxdisp, refinement=refinement, pooling=pooling, **TINY)
    out = run(cfg, h, w, return_intermediates=True)
    ph, pw = -(-h // 32) * 32, -(-w // 32) * 32
    for k in ("disp1", "disp2", "disp3"):
        assert out[k].shape == (1, 2, h, w)
        assert torch.isfinite(out[k]).all()
        assert (out[k] >= 0).all() and (out[k] <= maxdisp - 1).all()
    if refinement:
        for k in ("disp_refined", "occlusion", "occlusion_logit"):
            assert out[k].shape == (1, 1, h, w)
        assert (out["disp_refined"] >= 0).all()
        assert ((out["occlusion"] >= 0) & (out["occlusion"] <= 1)).all()
    else:
        assert "disp_refined" not in out and "occlusion" not in out
    assert out["features_left"].shape == (1, 32, ph // 4, pw // 4)
    assert out["features_right"].shape == (1, 32, ph // 4, pw // 4)
    assert out["cost_volume"].shape == (1, 64, maxdisp // 4, ph // 4, pw // 4)
    for k in ("cost1", "cost2", "cost3"):
        assert out[k].shape == (1, 2, maxdisp // 4, ph // 4, pw // 4)


def test_default_config_shapes_small_input():
    out = run(StereoDRNetConfig(maxdisp=16), 32, 64)
    assert out["disp_refined"].shape == (1, 1, 32, 64)


def test_skip_early_heads_same_disp3():
    cfg = StereoDRNetConfig(maxdisp=16, **TINY)
    a = run(cfg, 32, 64)
    b = run(cfg, 32, 64, skip_early_heads=True)
    assert "disp1" not in b and "disp2" not in b
    assert torch.equal(a["disp3"], b["disp3"])
    assert torch.equal(a["disp_refined"], b["disp_refined"])


def test_unbatched_infer():
    torch.manual_seed(0)
    m = StereoDRNet(StereoDRNetConfig(maxdisp=16, **TINY)).eval()
    with torch.no_grad():
        out = infer(m, torch.rand(3, 40, 40), torch.rand(3, 40, 40))
    assert out["disp3"].shape == (2, 40, 40)


def test_forward_requires_multiple():
    m = StereoDRNet(StereoDRNetConfig(maxdisp=16, **TINY)).eval()
    with pytest.raises(ValueError):
        m(torch.rand(1, 3, 48, 64), torch.rand(1, 3, 48, 64))


def test_config_validation_and_json():
    cfg = StereoDRNetConfig(maxdisp=40, refinement=False, pooling="pyramid")
    assert StereoDRNetConfig.from_json(cfg.to_json()) == cfg
    for bad in (dict(maxdisp=36), dict(pooling="spp"), dict(feature_blocks=[1, 0, 1]),
                dict(filter_dilations=[1, 2, 4, 8])):
        with pytest.raises(ValueError):
            StereoDRNetConfig(**bad)
    with pytest.raises(ValueError):
        StereoDRNetConfig.from_dict({"maxdisp": 32, "bogus": 1})


def test_dilations_128():
    assert StereoDRNetConfig().dilations_128() == [1, 1, 1, 2, 2, 2]
    assert StereoDRNetConfig(feature_blocks=[1, 1, 1]).dilations_128() == [1]
    assert StereoDRNetConfig(feature_blocks=[1, 1, 3]).dilations_128() == [1, 1, 2]
    assert StereoDRNetConfig(dilate_last_128=False).dilations_128() == [1] * 6


def test_cost_volume_formula():
    torch.manual_seed(0)
    fl, fr = torch.randn(1, 3, 2, 7, dtype=torch.float64), torch.randn(1, 3, 2, 7,
                                                                           dtype=torch.float64)
    cv = sd.build_cost_volume(fl, fr, 4)
    assert cv.shape == (1, 6, 4, 2, 7)
    for d in range(4):
        for x in range(7):
            left = fl[0, :, :, x] - fr[0, :, :, x - d] if x - d >= 0 else torch.zeros(3, 2)
            right = fr[0, :, :, x] - fl[0, :, :, x + d] if x + d < 7 else torch.zeros(3, 2)
            assert torch.allclose(cv[0, :3, d, :, x], left.double())
            assert torch.allclose(cv[0, 3:, d, :, x], right.double())


def test_regression_matches_trilinear_reference():
    torch.manual_seed(0)
    c = torch.randn(2, 2, 6, 5, 7, dtype=torch.float64) * 3
    a = sd.regress_disparity(c, 24, (20, 28), band=3)
    b = sd.regress_disparity_reference(c, 24, (20, 28))
    assert (a - b).abs().max() < 1e-10


def test_mode_window_regression():
    torch.manual_seed(0)
    c = torch.randn(2, 2, 6, 5, 7, dtype=torch.float64) * 3
    a = sd.regress_disparity(c, 24, (20, 28), band=3, mode_window=4)
    b = sd.regress_disparity_reference(c, 24, (20, 28), mode_window=4)
    assert (a - b).abs().max() < 1e-10
    assert (a - sd.regress_disparity(c, 24, (20, 28))).abs().max() > 0.1
    # a window wider than the range is the soft-argmax
    wide = sd.regress_disparity(c, 24, (20, 28), mode_window=24)
    assert (wide - sd.regress_disparity(c, 24, (20, 28))).abs().max() < 1e-10
    # the engine's hand-computed case (tests/regression.rs): -100 at plane 3, -99 at plane 6
    # of 8, 32 disparities; soft-argmax mixes the two peaks, the window keeps the first (13.5)
    c = torch.zeros(1, 1, 8, 2, 3, dtype=torch.float64)
    c[:, :, 3] = -100.0
    c[:, :, 6] = -99.0
    soft = sd.regress_disparity(c, 32, (8, 12))
    assert 17.0 < float(soft.min()) and float(soft.max()) < 18.0
    win = sd.regress_disparity(c, 32, (8, 12), mode_window=4)
    assert (win - 13.5).abs().max() < 1e-6


def test_regression_stays_float32_under_bf16_autocast():
    torch.manual_seed(0)
    c = torch.randn(1, 2, 6, 5, 7) * 3
    ref = sd.regress_disparity(c, 24, (20, 28), band=3)
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        a = sd.regress_disparity(c.bfloat16(), 24, (20, 28), band=3)
    assert a.dtype == torch.float32
    # only the bfloat16 rounding of the input cost remains (about 0.4 % of |cost|)
    assert (a - ref).abs().max() < 0.1, (a - ref).abs().max()


def test_interp_matrix_matches_pytorch():
    x = torch.randn(1, 1, 9, dtype=torch.float64)
    ref = torch.nn.functional.interpolate(x, size=36, mode="linear", align_corners=False)
    m = sd.interp_matrix(9, 36, torch.float64)
    assert torch.allclose(m @ x[0, 0], ref[0, 0])


def test_warp_formula():
    torch.manual_seed(0)
    x = torch.randn(1, 2, 3, 10, dtype=torch.float64)
    d = torch.rand(1, 1, 3, 10, dtype=torch.float64) * 14 - 2  # also out of range
    y = sd.warp(x, d)
    w = 10
    for r in range(3):
        for c in range(w):
            xs = min(max(c - float(d[0, 0, r, c]), 0.0), w - 1.0)
            x0 = int(xs // 1)
            x1 = min(x0 + 1, w - 1)
            f = xs - x0
            exp = (1 - f) * x[0, :, r, x0] + f * x[0, :, r, x1]
            assert torch.allclose(y[0, :, r, c], exp)
    # zero disparity is the identity, an integer shift moves pixels to the right
    assert torch.equal(sd.warp(x, torch.zeros_like(d)), x)
    s = sd.warp(x, torch.full_like(d, 2.0))
    assert torch.equal(s[..., 2:], x[..., :-2])


def test_weight_names_file_up_to_date(capsys):
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "weight_names.txt")
    with open(path) as f:
        text = f.read()
    lines = [l.strip() for l in text.split("\n") if l.strip() and not l.startswith("#")]
    assert lines == sd.weight_names()
    weight_names_script.main([])  # the command that writes the file, header included
    assert capsys.readouterr().out == text


def test_conv_bn_children():
    m = StereoDRNet(StereoDRNetConfig(**TINY))
    for name, mod in m.named_modules():
        if isinstance(mod, (sd.ConvBN2d, sd.ConvBN3d, sd.DeconvBN3d)):
            assert [n for n, _ in mod.named_children()] == ["conv", "bn"], name
            assert mod.conv.bias is None
    for name in ("pool.conv35", "filter.head1", "filter.head2", "filter.head3",
                 "refine.conv14"):
        assert m.get_submodule(name).bias is not None
