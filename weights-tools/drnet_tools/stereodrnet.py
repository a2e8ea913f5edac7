"""PyTorch reference implementation of StereoDRNet (Chabra et al., CVPR 2019).

This module is the oracle of the project: it defines the weight names the Rust engine loads
and produces the golden tensors the engine is tested against.  It follows the paper's tables
"Full StereoDRNet architecture" and "Refinement network" as settled by the project's
architecture note (where the two disagree, the note wins).

Readings of the paper
=====================
Every point below is a choice the engine must reproduce bit-for-bit (up to float rounding).

General
  R1  Every convolution is conv (bias=False) + BatchNorm + ReLU unless stated otherwise.
      Convolutions without BN have bias=True: row 35 (1x1 conv 128->32), the three 3D
      prediction heads (rows 46, 54, 62) and the refinement's final conv (row 14).
  R2  "same" padding everywhere: padding = dilation * (k // 2).  Stride-2 convs (2D and 3D)
      use k=3, padding 1.  BatchNorm eps = cfg.bn_eps (1e-5), eval mode (running stats).
  R3  The whole network runs on the padded input (H, W multiples of cfg.pad_multiple, 32 by
      default; pad bottom/right by edge replication, see `infer`).  Every full-resolution
      output is cropped back to the input size only at the very end, so the refinement's
      warp clamps at the *padded* border.
  R4  Images are RGB in [0, 1], normalised with ImageNet mean (0.485, 0.456, 0.406) and std
      (0.229, 0.224, 0.225) before the network; the refinement sees the normalised images.

Feature extraction (shared weights; left and right run separately through the same weights)
  R5  "res block" = PSMNet BasicBlock: conv-BN-ReLU, conv-BN, + shortcut, no ReLU after the
      add.  Both convs of a block use the block's dilation (padding = dilation).  The
      shortcut is the identity, or 1x1 conv (bias=False) + BN when channels or stride
      change (only the first block of the 64- and 128-channel stages: 32->64, 64->128).
  R6  Row 2 = 3x3 conv 3->32 stride 2; rows 3-4 = two 3x3 convs 32->32; rows 5-7 =
      feature_blocks[0] res blocks of 32; row 8 = 3x3 conv 32->32 stride 2 (a plain conv,
      not a res block: the table lists it as its own row); rows 9-22 = feature_blocks[1]
      res blocks of 64 (the table's count is 15: 14 rows for "x 15", read as 15 blocks);
      rows 23-28 = feature_blocks[2] res blocks of 128 (6).
  R7  Dilation in the 128-channel stage: with cfg.dilate_last_128 (default True, as PSMNet
      whose layer4 = the last 3 of these 6 blocks uses dilation 2) the last
      n // 2 blocks of the stage have dilation 2, the first n - n // 2 have dilation 1
      (n = feature_blocks[2]; n = 6 -> blocks 3, 4, 5 dilated; n = 1 -> none).
  R8  Vortex pooling (rows 29-32), all on the output of row 28 (128 ch):
      29: global average over the whole (padded) H/4 x W/4 map, broadcast back (the
          table's bilinear interpolation of a 1x1 map is a constant); no conv on it.
      30/31/32: AvgPool2d(k, stride 1, padding k // 2, count_include_pad=False) for
          k = 3, 5, 15 (border windows average only the pixels inside the image), each
          followed by a 3x3 conv 128->128 with dilation k (3, 5, 15; padding = dilation)
          + BN + ReLU.
      33: concat in exactly this order: [row 22 (64), row 28 (128), 29, 30, 31, 32] = 704.
      34: 3x3 conv 704->128 + BN + ReLU.   35: 1x1 conv 128->32 with bias, no BN, no ReLU.
  R9  Pyramid pooling (cfg.pooling = "pyramid", PSMNet's SPP for the paper's ablation):
      for s in (64, 32, 16, 8) (in H/4 pixels): AvgPool2d(s, stride s, ceil_mode=True)
      (a partial last window averages only its in-image pixels), 1x1 conv 128->32 + BN +
      ReLU, bilinear upsampling back to H/4 x W/4 (align_corners=False); concat
      [row 22, row 28, s=8, s=16, s=32, s=64] = 320 ch; 3x3 conv 320->128 + BN + ReLU;
      1x1 conv 128->32 with bias.  (Not needed by the engine's default model.)

Cost volume (row 36)
  R10 For every plane d = 0 .. D/4 - 1 (D = cfg.maxdisp), channels 0..31:
      fL(y, x) - fR(y, x - d), zero where x - d < 0; channels 32..63:
      fR(y, x) - fL(y, x + d), zero where x + d >= W/4.  Layout (B, 64, D/4, H/4, W/4).

Cost filtering (rows 37-62), 3x3x3 convs, padding = dilation, stride-2 convs padding 1
  R11 37 = conv 64->32, 38 = conv 32->32 (38 feeds every head).
      block 1: 39 = conv s2 (38); 40 = conv (39); 41/42/43 = conv dil 1/2/4 (39);
               44 = conv 96->32 on concat(41, 42, 43); 45 = deconv (44);
               Pred1 = head1(45 + 38).
      block 2: 47 = conv s2 (45); 48 = relu(bn(conv(47)) + 40); 49..51 = dil convs (48);
               52 = conv 96->32 on concat; 53 = deconv (52); Pred2 = head2(53 + 38).
      block 3: 55 = conv s2 (53); 56 = relu(bn(conv(55)) + 48); 57..59 = dil convs (56);
               60 = conv 96->32 on concat; 61 = deconv (60); Pred3 = head3(61 + 38).
      Note that row 40 of block 1 is only used as the skip of row 48 (41-43 read 39),
      exactly as the table reads.  The dilated convs read the row above them (39, 48,
      56) in blocks 2 and 3 as well.
  R12 "+ 40"-style adds: add after the conv's BN, ReLU applied to the sum.
  R13 deconv = ConvTranspose3d(32, 32, k=3, stride 2, padding 1, output_padding 1,
      bias=False) + BN + ReLU.  Its weight is stored in PyTorch's transposed layout
      (C_in, C_out, kD, kH, kW): out[o, 2i - 1 + k] += in[i] * w[c_in, o, k] per axis.
  R14 Pred_k = head_k(deconv_k + out38), head = Conv3d 32->2, 3x3x3, padding 1,
      bias=True, no BN/ReLU.  Channel 0 = left view's cost, channel 1 = right view's.
      Heads 1 and 2 (and their regressions) can be skipped at inference.

Disparity regression (rows 63-64, Eq. 1)
  R15 Each channel of Pred_k is upsampled trilinearly from (D/4, H/4, W/4) to
      (D, H, W) with align_corners=False semantics: per axis, for output index i,
      src = max((i + 0.5) * in / out - 0.5, 0), i0 = floor(src), i1 = min(i0 + 1, in - 1),
      l = src - i0, value = (1 - l) * v[i0] + l * v[i1]; the three axes are separable.
      Then p = softmax over d of (-C), disparity = sum_{d=0}^{D-1} d * p(d).
      (d runs from 0, as in PSMNet, where the paper's Eq. 1 writes 1..N.)
      The implementation here never holds the full D x H x W volume: it works on bands
      of output rows (see `regress_disparity`).  The engine should fuse the upsampling,
      softmax and sum per pixel (online softmax).
  R16 disp_k has two channels: channel 0 = left-view disparity dL >= 0 (left x matches
      right x - dL), channel 1 = right-view disparity dR >= 0 (right x matches left x + dR).

Refinement (Table "Refinement network"), full (padded) resolution
  R17 DL = disp3[:, 0], DR = disp3[:, 1], in pixels, fed raw (not normalised).
  R18 Warp W(X, D)(y, x) samples X at (y, x - D(y, x)), bilinear in x only, with the
      sample position clamped to the border:
          xs = clamp(x - D(y, x), 0, W - 1); x0 = floor(xs); x1 = min(x0 + 1, W - 1);
          f = xs - x0; W(X, D)(y, x) = (1 - f) * X(y, x0) + f * X(y, x1).
  R19 Ep = |W(IR, DL) - IL| (3 ch, normalised images; the table's row 1 and the note: the
      right image is warped with the *left* disparity, not Eq. 5's D_r);
      refine.photo = 3x3 conv on concat[Ep, IL] (6 -> 16) + BN + ReLU.
      Eg = |W(DR, DL) - DL| (1 ch); refine.geo = 3x3 conv on concat[Eg, DL] (2 -> 16)
      + BN + ReLU.  (The paper text says "convolution followed by batch normalization";
      the note adds the ReLU, as every other conv.)
  R20 concat [photo, geo] -> 32 ch (the table's "concat 5,6 I_L" would give 35 channels,
      the "32" of its output column wins; IL is not concatenated again);
      six BasicBlocks of 32 ch with dilations cfg.refine_dilations (1, 2, 4, 8, 1, 1);
      refine.conv14 = 3x3 conv 32->2 with bias: channel 0 = residual R, channel 1 =
      occlusion logit.  Dref = relu(DL + R), occlusion = sigmoid(logit).

Weight names: see weight_names.txt (written by `python3 weights-tools/weight_names.py`).  Every
conv + BN pair is a module with children `conv` and `bn`, so its tensors are
`<name>.conv.weight`, `<name>.bn.weight`, `<name>.bn.bias`, `<name>.bn.running_mean`,
`<name>.bn.running_var`; convs without BN are plain modules: `<name>.weight`,
`<name>.bias`.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


# --------------------------------------------------------------------------- config
@dataclass
class StereoDRNetConfig:
    maxdisp: int = 192
    refinement: bool = True
    pooling: str = "vortex"  # "vortex" | "pyramid"
    feature_blocks: List[int] = field(default_factory=lambda: [3, 15, 6])
    dilate_last_128: bool = True
    filter_dilations: List[int] = field(default_factory=lambda: [1, 2, 4])
    refine_dilations: List[int] = field(default_factory=lambda: [1, 2, 4, 8, 1, 1])
    bn_eps: float = 1e-5
    pad_multiple: int = 32

    def __post_init__(self):
        self.feature_blocks = [int(v) for v in self.feature_blocks]
        self.filter_dilations = [int(v) for v in self.filter_dilations]
        self.refine_dilations = [int(v) for v in self.refine_dilations]
        if self.maxdisp <= 0 or self.maxdisp % 8 != 0:
            raise ValueError(f"maxdisp must be a positive multiple of 8, got {self.maxdisp}")
        if self.pooling not in ("vortex", "pyramid"):
            raise ValueError(f"pooling must be 'vortex' or 'pyramid', got {self.pooling!r}")
        if len(self.feature_blocks) != 3 or any(v < 0 for v in self.feature_blocks):
            raise ValueError("feature_blocks must be 3 non-negative counts")
        if self.feature_blocks[1] < 1 or self.feature_blocks[2] < 1:
            raise ValueError("the 64- and 128-channel stages need at least one block")
        if not 1 <= len(self.filter_dilations) <= 3:
            raise ValueError("filter_dilations must have 1 to 3 entries (rows 41-43)")
        if self.pad_multiple % 8 != 0:
            raise ValueError("pad_multiple must be a multiple of 8 (H/4, W/4 must be even)")

    def dilations_128(self) -> List[int]:
        n = self.feature_blocks[2]
        k = n // 2 if self.dilate_last_128 else 0
        return [1] * (n - k) + [2] * k

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "StereoDRNetConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown config keys: {sorted(unknown)}")
        return cls(**d)

    @classmethod
    def from_json(cls, s: str) -> "StereoDRNetConfig":
        return cls.from_dict(json.loads(s))


# --------------------------------------------------------------------------- blocks
class ConvBN2d(nn.Module):
    """conv (no bias) + BN (+ ReLU when relu=True).  Children: conv, bn."""

    def __init__(self, cin, cout, k=3, stride=1, dilation=1, relu=True, eps=1e-5):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, dilation * (k // 2), dilation, bias=False)
        self.bn = nn.BatchNorm2d(cout, eps=eps)
        self.relu = relu

    def forward(self, x, add=None):
        y = self.bn(self.conv(x))
        if add is not None:
            y = y + add
        return F.relu(y) if self.relu else y


class ConvBN3d(nn.Module):
    """3x3x3 conv3d (no bias) + BN + ReLU; `add` is added after BN, before ReLU."""

    def __init__(self, cin, cout, stride=1, dilation=1, eps=1e-5):
        super().__init__()
        self.conv = nn.Conv3d(cin, cout, 3, stride, dilation, dilation, bias=False)
        self.bn = nn.BatchNorm3d(cout, eps=eps)

    def forward(self, x, add=None):
        y = self.bn(self.conv(x))
        if add is not None:
            y = y + add
        return F.relu(y)


class DeconvBN3d(nn.Module):
    """ConvTranspose3d(k3, s2, p1, output_padding 1, no bias) + BN + ReLU."""

    def __init__(self, cin, cout, eps=1e-5):
        super().__init__()
        self.conv = nn.ConvTranspose3d(cin, cout, 3, 2, 1, output_padding=1, bias=False)
        self.bn = nn.BatchNorm3d(cout, eps=eps)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


class BasicBlock(nn.Module):
    """PSMNet BasicBlock: conv-BN-ReLU, conv-BN, + shortcut; no ReLU after the add."""

    def __init__(self, cin, cout, stride=1, dilation=1, eps=1e-5):
        super().__init__()
        self.conv1 = ConvBN2d(cin, cout, 3, stride, dilation, relu=True, eps=eps)
        self.conv2 = ConvBN2d(cout, cout, 3, 1, dilation, relu=False, eps=eps)
        if stride != 1 or cin != cout:
            self.downsample = ConvBN2d(cin, cout, 1, stride, 1, relu=False, eps=eps)
        else:
            self.downsample = None

    def forward(self, x):
        sc = x if self.downsample is None else self.downsample(x)
        return self.conv2(self.conv1(x)) + sc


# --------------------------------------------------------------------------- features
class FeatureExtraction(nn.Module):
    """Rows 2-28.  Returns (row 22 output [64 ch], row 28 output [128 ch]) at H/4."""

    def __init__(self, cfg: StereoDRNetConfig):
        super().__init__()
        e = cfg.bn_eps
        n32, n64, n128 = cfg.feature_blocks
        self.conv2 = ConvBN2d(3, 32, 3, 2, eps=e)
        self.conv3 = ConvBN2d(32, 32, eps=e)
        self.conv4 = ConvBN2d(32, 32, eps=e)
        self.stage32 = nn.ModuleList([BasicBlock(32, 32, eps=e) for _ in range(n32)])
        self.conv8 = ConvBN2d(32, 32, 3, 2, eps=e)
        self.stage64 = nn.ModuleList(
            [BasicBlock(32 if i == 0 else 64, 64, eps=e) for i in range(n64)])
        self.stage128 = nn.ModuleList(
            [BasicBlock(64 if i == 0 else 128, 128, dilation=d, eps=e)
             for i, d in enumerate(cfg.dilations_128())])

    def forward(self, x):
        x = self.conv4(self.conv3(self.conv2(x)))
        for b in self.stage32:
            x = b(x)
        x = self.conv8(x)
        for b in self.stage64:
            x = b(x)
        x22 = x
        for b in self.stage128:
            x = b(x)
        return x22, x


class VortexPooling(nn.Module):
    """Rows 29-35."""

    SIZES = (3, 5, 15)

    def __init__(self, cfg: StereoDRNetConfig):
        super().__init__()
        e = cfg.bn_eps
        self.branch3 = ConvBN2d(128, 128, 3, 1, 3, eps=e)    # row 30
        self.branch5 = ConvBN2d(128, 128, 3, 1, 5, eps=e)    # row 31
        self.branch15 = ConvBN2d(128, 128, 3, 1, 15, eps=e)  # row 32
        self.conv34 = ConvBN2d(64 + 128 + 4 * 128, 128, 3, eps=e)
        self.conv35 = nn.Conv2d(128, 32, 1, bias=True)

    def forward(self, x22, x28):
        h, w = x28.shape[-2:]
        gap = x28.mean(dim=(2, 3), keepdim=True).expand(-1, -1, h, w)  # row 29
        outs = [x22, x28, gap]
        for k in self.SIZES:
            pooled = F.avg_pool2d(x28, k, 1, k // 2, count_include_pad=False)
            outs.append(getattr(self, f"branch{k}")(pooled))
        return self.conv35(self.conv34(torch.cat(outs, 1)))


class PyramidPooling(nn.Module):
    """PSMNet's SPP (for the paper's pooling ablation), same rows 33-35 after it."""

    SIZES = (64, 32, 16, 8)

    def __init__(self, cfg: StereoDRNetConfig):
        super().__init__()
        e = cfg.bn_eps
        for s in self.SIZES:
            setattr(self, f"branch{s}", ConvBN2d(128, 32, 1, eps=e))
        self.conv34 = ConvBN2d(64 + 128 + 4 * 32, 128, 3, eps=e)
        self.conv35 = nn.Conv2d(128, 32, 1, bias=True)

    def forward(self, x22, x28):
        h, w = x28.shape[-2:]
        outs = [x22, x28]
        for s in reversed(self.SIZES):  # 8, 16, 32, 64 as PSMNet concatenates
            p = F.avg_pool2d(x28, s, s, 0, ceil_mode=True, count_include_pad=False)
            p = getattr(self, f"branch{s}")(p)
            outs.append(F.interpolate(p, size=(h, w), mode="bilinear", align_corners=False))
        return self.conv35(self.conv34(torch.cat(outs, 1)))


# --------------------------------------------------------------------------- cost volume
def build_cost_volume(fl: torch.Tensor, fr: torch.Tensor, planes: int) -> torch.Tensor:
    """Row 36: (B, 64, planes, H, W); left half fL(x)-fR(x-d), right half fR(x)-fL(x+d)."""
    b, c, h, w = fl.shape
    cost = fl.new_zeros(b, 2 * c, planes, h, w)
    for d in range(planes):
        if d >= w:
            break
        if d == 0:
            cost[:, :c, 0] = fl - fr
            cost[:, c:, 0] = fr - fl
        else:
            cost[:, :c, d, :, d:] = fl[..., d:] - fr[..., :-d]
            cost[:, c:, d, :, :-d] = fr[..., :-d] - fl[..., d:]
    return cost


# --------------------------------------------------------------------------- filtering
class FilterBlock(nn.Module):
    """One dilated residual cost-filtering block; names carry the table's row numbers."""

    def __init__(self, k: int, dilations: List[int], eps: float):
        super().__init__()
        base = 39 + 8 * (k - 1)  # 39, 47, 55
        self.rows = base
        self.dilations = list(dilations)
        setattr(self, f"conv{base}", ConvBN3d(32, 32, stride=2, eps=eps))
        setattr(self, f"conv{base + 1}", ConvBN3d(32, 32, eps=eps))
        for i, d in enumerate(self.dilations):
            setattr(self, f"conv{base + 2 + i}", ConvBN3d(32, 32, dilation=d, eps=eps))
        setattr(self, f"conv{base + 5}", ConvBN3d(32 * len(self.dilations), 32, eps=eps))
        setattr(self, f"deconv{base + 6}", DeconvBN3d(32, 32, eps=eps))

    def forward(self, x, skip=None):
        """x = previous block's deconv output (or row 38); skip = previous row 40/48.

        Returns (deconv output at D/4, the "+40"-row output at D/8)."""
        b = self.rows
        down = getattr(self, f"conv{b}")(x)
        mid = getattr(self, f"conv{b + 1}")(down, add=skip)
        # block 1: 41-43 read 39; blocks 2, 3: 49-51 / 57-59 read 48 / 56.
        src = down if skip is None else mid
        dil = [getattr(self, f"conv{b + 2 + i}")(src) for i in range(len(self.dilations))]
        fused = getattr(self, f"conv{b + 5}")(torch.cat(dil, 1))
        return getattr(self, f"deconv{b + 6}")(fused), mid


class CostFiltering(nn.Module):
    """Rows 37-62."""

    def __init__(self, cfg: StereoDRNetConfig):
        super().__init__()
        e = cfg.bn_eps
        self.conv37 = ConvBN3d(64, 32, eps=e)
        self.conv38 = ConvBN3d(32, 32, eps=e)
        self.block1 = FilterBlock(1, cfg.filter_dilations, e)
        self.block2 = FilterBlock(2, cfg.filter_dilations, e)
        self.block3 = FilterBlock(3, cfg.filter_dilations, e)
        self.head1 = nn.Conv3d(32, 2, 3, 1, 1, bias=True)  # row 46
        self.head2 = nn.Conv3d(32, 2, 3, 1, 1, bias=True)  # row 54
        self.head3 = nn.Conv3d(32, 2, 3, 1, 1, bias=True)  # row 62

    def forward(self, cost, heads=(1, 2, 3)):
        x38 = self.conv38(self.conv37(cost))
        y45, x40 = self.block1(x38)
        y53, x48 = self.block2(y45, x40)
        y61, _ = self.block3(y53, x48)
        out = {}
        for k, y in ((1, y45), (2, y53), (3, y61)):
            if k in heads:
                out[f"cost{k}"] = getattr(self, f"head{k}")(y + x38)
        return out


# --------------------------------------------------------------------------- regression
def interp_matrix(n_in: int, n_out: int, dtype=torch.float32, device=None) -> torch.Tensor:
    """(n_out, n_in) matrix of 1D linear interpolation, align_corners=False (PyTorch)."""
    i = torch.arange(n_out, dtype=torch.float64)
    src = ((i + 0.5) * (n_in / n_out) - 0.5).clamp(min=0.0)
    i0 = src.floor().long().clamp(max=n_in - 1)
    i1 = (i0 + 1).clamp(max=n_in - 1)
    l1 = src - i0.double()
    m = torch.zeros(n_out, n_in, dtype=torch.float64)
    m[torch.arange(n_out), i0] += 1.0 - l1
    m[torch.arange(n_out), i1] += l1
    return m.to(dtype=dtype, device=device)


def regress_disparity(cost: torch.Tensor, maxdisp: int, out_hw, band: int = 32,
                      mode_window: Optional[int] = None) -> torch.Tensor:
    """Rows 63-64: trilinear upsample (B,C,D/4,H/4,W/4) -> (B,C,maxdisp,H,W), softmax of
    -cost over D, expectation of d.  Returns (B, C, H, W).

    mode_window=R (not in the paper; the engine's Regression::ModeWindow): the expectation
    only over |d - d*| <= R, d* the most likely disparity (first argmax), renormalised there
    ("sub-pixel MAP", Tulyakov et al. 2018).

    Works on bands of `band` output rows so the full (maxdisp, H, W) volume is never
    held; numerically equal (up to rounding) to F.interpolate(mode='trilinear',
    align_corners=False) followed by softmax and the weighted sum.

    Computed in float32 (or float64) also under bfloat16 autocast: the expectation over up to
    192 planes in bfloat16 (8 significant bits) would round disparities by up to 0.5 px."""
    if cost.dtype in (torch.float16, torch.bfloat16):
        cost = cost.float()
    with torch.autocast(device_type=cost.device.type, enabled=False):
        return _regress_disparity(cost, maxdisp, out_hw, band, mode_window)


def _window(p: torch.Tensor, disp: torch.Tensor, radius: Optional[int]) -> torch.Tensor:
    """p restricted to the mode window (dim 2) and renormalised; p itself for radius None."""
    if radius is None:
        return p
    q = p * ((disp - p.argmax(2, keepdim=True)).abs() <= radius)
    return q / q.sum(2, keepdim=True)


def _regress_disparity(cost: torch.Tensor, maxdisp: int, out_hw, band: int,
                       mode_window: Optional[int] = None) -> torch.Tensor:
    b, c, d4, h4, w4 = cost.shape
    h, w = out_hw
    dt, dev = cost.dtype, cost.device
    md = interp_matrix(d4, maxdisp, dt, dev)
    mh = interp_matrix(h4, h, dt, dev)
    mw = interp_matrix(w4, w, dt, dev)
    disp = torch.arange(maxdisp, dtype=dt, device=dev).view(1, 1, maxdisp, 1, 1)
    # W and D first at H/4 rows (small), then H per band.
    x = torch.einsum("bcdhw,Ww->bcdhW", cost, mw)
    x = torch.einsum("bcdhW,Dd->bcDhW", x, md)  # (B, C, maxdisp, H/4, W)
    out = cost.new_empty(b, c, h, w)
    for y0 in range(0, h, band):
        y1 = min(h, y0 + band)
        rows = mh[y0:y1]
        nz = rows.abs().sum(0).nonzero().flatten()
        lo, hi = int(nz.min()), int(nz.max()) + 1
        v = torch.einsum("bcDhW,yh->bcDyW", x[:, :, :, lo:hi], rows[:, lo:hi])
        p = _window(torch.softmax(-v, dim=2), disp, mode_window)
        out[:, :, y0:y1] = (p * disp).sum(2)
    return out


def regress_disparity_reference(cost: torch.Tensor, maxdisp: int, out_hw,
                                mode_window: Optional[int] = None) -> torch.Tensor:
    """Straightforward version (materialises the volume); used by the tests."""
    up = F.interpolate(cost, size=(maxdisp, *out_hw), mode="trilinear", align_corners=False)
    disp = torch.arange(maxdisp, dtype=cost.dtype, device=cost.device).view(1, 1, -1, 1, 1)
    p = _window(torch.softmax(-up, dim=2), disp, mode_window)
    return (p * disp).sum(2)


# --------------------------------------------------------------------------- refinement
def warp(x: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """W(X, D)(y, x) = X(y, x - D(y, x)), bilinear in x, border-clamped sample position.

    x: (B, C, H, W); disp: (B, 1, H, W)."""
    b, c, h, w = x.shape
    xs = torch.arange(w, dtype=x.dtype, device=x.device).view(1, 1, 1, w) - disp
    xs = xs.clamp(0.0, float(w - 1))
    x0f = xs.floor()
    f = xs - x0f
    x0 = x0f.long()
    x1 = (x0 + 1).clamp(max=w - 1)
    x0 = x0.expand(b, c, h, w)
    x1 = x1.expand(b, c, h, w)
    f = f.expand(b, c, h, w)
    return (1.0 - f) * torch.gather(x, 3, x0) + f * torch.gather(x, 3, x1)


class Refinement(nn.Module):
    def __init__(self, cfg: StereoDRNetConfig):
        super().__init__()
        e = cfg.bn_eps
        self.photo = ConvBN2d(6, 16, eps=e)  # row 5 (on row 2 = concat[Ep, IL])
        self.geo = ConvBN2d(2, 16, eps=e)    # row 6 (on row 4 = concat[Eg, DL])
        self.blocks = nn.ModuleList(
            [BasicBlock(32, 32, dilation=d, eps=e) for d in cfg.refine_dilations])  # 8-13
        self.conv14 = nn.Conv2d(32, 2, 3, 1, 1, bias=True)

    def forward(self, il, ir, dl, dr):
        ep = (warp(ir, dl) - il).abs()
        eg = (warp(dr, dl) - dl).abs()
        x = torch.cat([self.photo(torch.cat([ep, il], 1)),
                       self.geo(torch.cat([eg, dl], 1))], 1)
        for blk in self.blocks:
            x = blk(x)
        y = self.conv14(x)
        res, logit = y[:, 0:1], y[:, 1:2]
        return F.relu(dl + res), logit


# --------------------------------------------------------------------------- model
class StereoDRNet(nn.Module):
    def __init__(self, cfg: Optional[StereoDRNetConfig] = None):
        super().__init__()
        self.cfg = cfg or StereoDRNetConfig()
        self.feature = FeatureExtraction(self.cfg)
        self.pool = (VortexPooling if self.cfg.pooling == "vortex" else PyramidPooling)(self.cfg)
        self.filter = CostFiltering(self.cfg)
        self.refine = Refinement(self.cfg) if self.cfg.refinement else None

    def features(self, img):
        return self.pool(*self.feature(img))

    def forward(self, left, right, return_intermediates: bool = False,
                skip_early_heads: bool = False,
                mode_window: Optional[int] = None) -> Dict[str, torch.Tensor]:
        cfg = self.cfg
        h, w = left.shape[-2:]
        m = cfg.pad_multiple
        if h % m or w % m:
            raise ValueError(f"input {h}x{w} is not a multiple of {m}; use infer() to pad")
        fl, fr = self.features(left), self.features(right)
        cost = build_cost_volume(fl, fr, cfg.maxdisp // 4)
        heads = (3,) if skip_early_heads else (1, 2, 3)
        preds = self.filter(cost, heads)
        out: Dict[str, torch.Tensor] = {}
        for k in heads:
            out[f"disp{k}"] = regress_disparity(preds[f"cost{k}"], cfg.maxdisp, (h, w),
                                                mode_window=mode_window)
        if self.refine is not None:
            d3 = out["disp3"]
            dref, logit = self.refine(left, right, d3[:, 0:1], d3[:, 1:2])
            out["disp_refined"] = dref
            out["occlusion_logit"] = logit
            out["occlusion"] = torch.sigmoid(logit)
        if return_intermediates:
            out["features_left"] = fl
            out["features_right"] = fr
            out["cost_volume"] = cost
            out.update(preds)
        return out


# --------------------------------------------------------------------------- helpers
def normalize(img01: torch.Tensor) -> torch.Tensor:
    """ImageNet normalisation of RGB in [0, 1]; (B,3,H,W) or (3,H,W)."""
    shape = (1, 3, 1, 1) if img01.dim() == 4 else (3, 1, 1)
    mean = torch.tensor(IMAGENET_MEAN, dtype=img01.dtype, device=img01.device).view(shape)
    std = torch.tensor(IMAGENET_STD, dtype=img01.dtype, device=img01.device).view(shape)
    return (img01 - mean) / std


FULL_RES_KEYS = ("disp1", "disp2", "disp3", "disp_refined", "occlusion_logit", "occlusion")


def pad_to_multiple(x: torch.Tensor, m: int) -> torch.Tensor:
    h, w = x.shape[-2:]
    ph, pw = (-h) % m, (-w) % m
    if ph == 0 and pw == 0:
        return x
    return F.pad(x, (0, pw, 0, ph), mode="replicate")


def infer(model: StereoDRNet, left01: torch.Tensor, right01: torch.Tensor,
          **kwargs) -> Dict[str, torch.Tensor]:
    """Normalise, pad bottom/right by edge replication to cfg.pad_multiple, run, crop every
    full-resolution output back to the input size (intermediates stay at padded size)."""
    squeeze = left01.dim() == 3
    if squeeze:
        left01, right01 = left01[None], right01[None]
    h, w = left01.shape[-2:]
    m = model.cfg.pad_multiple
    # normalising before or after edge-replication padding is the same per pixel
    l = pad_to_multiple(normalize(left01), m)
    r = pad_to_multiple(normalize(right01), m)
    out = model(l, r, **kwargs)
    for k in FULL_RES_KEYS:
        if k in out:
            out[k] = out[k][..., :h, :w]
    if squeeze:
        out = {k: v[0] for k, v in out.items()}
    return out


def weight_names(cfg: Optional[StereoDRNetConfig] = None) -> List[str]:
    """Lines 'name shape' for every tensor the weight file holds (num_batches_tracked
    dropped), in state_dict order."""
    model = StereoDRNet(cfg or StereoDRNetConfig())
    lines = []
    for k, v in model.state_dict().items():
        if k.endswith("num_batches_tracked"):
            continue
        lines.append(f"{k} {list(v.shape)}")
    return lines

