"""Multiply-accumulate (MAC) count of StereoDRNet, layer by layer (command line:
``python3 weights-tools/flops.py``).

Conventions (the paper quotes "FLOPS needed by the convolution layers" in GMac):
  * conv: MACs = output elements x (C_in / groups) x kernel volume (bias and BN ignored:
    BN folds into the conv, ReLU/adds/pooling are not MACs);
  * transposed conv (rows 45, 53, 61): the taps that touch the input, i.e.
    input elements x C_out x kernel volume (= what a gather implementation does
    on average: 27/8 taps per output voxel).  The alternative some counters use, a dense
    3x3x3 conv at the output resolution, is 8x larger and reported as `deconv_dense`;
  * the shared feature extractor counts twice (left and right images);
  * regression (rows 63-64) is not a convolution; it is reported separately: trilinear
    upsampling as 8 MACs per output voxel and channel, the expectation sum d p(d) as 1.
The model is run on the "meta" device, so no memory or time is spent on real tensors.
"""
from __future__ import annotations

from collections import OrderedDict

import torch
import torch.nn as nn

from . import stereodrnet as sd


def count_macs(cfg: sd.StereoDRNetConfig, width: int, height: int,
               skip_early_heads: bool = False) -> dict:
    """Returns {'layers': [dict(name, op, out_shape, calls, gmac)], 'totals': {...}}.

    width/height are the input size; they are padded up to cfg.pad_multiple."""
    m = cfg.pad_multiple
    pw, ph = -(-width // m) * m, -(-height // m) * m
    with torch.device("meta"):
        model = sd.StereoDRNet(cfg).eval()
    layers: "OrderedDict[str, dict]" = OrderedDict()
    names = {mod: n for n, mod in model.named_modules()}

    def hook(mod, inp, out):
        n = names[mod]
        if isinstance(mod, nn.ConvTranspose3d):
            x = inp[0]
            macs = x[0].numel() * mod.out_channels * mod.weight[0, 0].numel()
            dense = out[0].numel() * mod.in_channels * mod.weight[0, 0].numel()
            op = "deconv3d"
        else:
            k = mod.weight[0].numel()  # C_in / groups x kernel volume
            macs = out[0].numel() * k
            dense = macs
            op = "conv3d" if isinstance(mod, nn.Conv3d) else "conv2d"
        e = layers.setdefault(n, dict(name=n, op=op, out_shape=list(out.shape[1:]),
                                      calls=0, mac=0, mac_dense=0))
        e["calls"] += 1
        e["mac"] += macs
        e["mac_dense"] += dense

    for mod in model.modules():
        if isinstance(mod, (nn.Conv2d, nn.Conv3d, nn.ConvTranspose3d)):
            mod.register_forward_hook(hook)

    regress = []

    def fake_regress(cost, maxdisp, out_hw, band=32, mode_window=None):
        b, c = cost.shape[:2]
        vox = maxdisp * out_hw[0] * out_hw[1] * c
        regress.append(vox)
        return cost.new_empty(b, c, *out_hw)

    orig = sd.regress_disparity
    sd.regress_disparity = fake_regress
    try:
        with torch.no_grad():
            x = torch.empty(1, 3, ph, pw, device="meta")
            model(x, x, skip_early_heads=skip_early_heads)
    finally:
        sd.regress_disparity = orig

    rows = []
    tot = dict(feature=0, pool=0, filter3d=0, refine=0)
    dense_extra = 0
    for e in layers.values():
        part = e["name"].split(".")[0]
        key = {"feature": "feature", "pool": "pool", "filter": "filter3d",
               "refine": "refine"}[part]
        tot[key] += e["mac"]
        dense_extra += e["mac_dense"] - e["mac"]
        rows.append(dict(name=e["name"], op=e["op"], out_shape=e["out_shape"],
                         calls=e["calls"], gmac=e["mac"] / 1e9,
                         gmac_dense=e["mac_dense"] / 1e9))
    g = 1e9
    conv2d = (tot["feature"] + tot["pool"]) / g
    totals = dict(
        input=f"{width}x{height}", padded=f"{pw}x{ph}", maxdisp=cfg.maxdisp,
        feature_2d=conv2d, filter_3d=tot["filter3d"] / g, refine_2d=tot["refine"] / g,
        unrefined=conv2d + tot["filter3d"] / g,
        total=(sum(tot.values())) / g,
        total_deconv_dense=(sum(tot.values()) + dense_extra) / g,
        regression_trilinear=8 * sum(regress) / g,
        regression_expectation=sum(regress) / g,
    )
    return dict(layers=rows, totals=totals)


def format_table(res: dict) -> str:
    lines = [f"{'layer':40s} {'op':9s} {'output (C,[D],H,W)':22s} {'calls':>5s} {'GMac':>9s}"]
    for r in res["layers"]:
        shp = "x".join(str(s) for s in r["out_shape"])
        lines.append(f"{r['name']:40s} {r['op']:9s} {shp:22s} {r['calls']:5d} "
                     f"{r['gmac']:9.3f}")
    t = res["totals"]
    lines.append("")
    for k, v in t.items():
        lines.append(f"{k:28s} {v:.2f}" if isinstance(v, float) else f"{k:28s} {v}")
    return "\n".join(lines)

