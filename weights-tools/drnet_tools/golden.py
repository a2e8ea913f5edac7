"""The golden test files of the Rust engine: tests/data/<case>.{weights,golden}.safetensors
(written by ``python3 weights-tools/golden.py [--out DIR]``).

For each case:
  * weights: seeded random weights, rounded to values exactly representable in f16 and
    stored as f16 (so the PyTorch model and the engine use bit-identical weights).  Conv
    weights are N(0, 2 / fan_in); batch-norm weight/bias are random (not 1/0) and the
    running statistics are calibrated on the case's own input, layer by layer in forward
    order, then perturbed (mean + 0.1 std noise, var x U(0.8, 1.25)), so activations stay
    O(1) and BN is far from the identity.  The convs without BN (row 35, the 3D heads,
    the refinement's last conv) are rescaled to a target output std, which sets how peaked
    the disparity softmax is (its mean max-probability is printed and stored).
  * inputs: a textured two-layer scene (crops of skimage.data images): a background with
    one integer disparity and a foreground rectangle with a larger one, rendered for both
    views (so there are real occlusions), plus N(0, 0.01) noise, clipped to [0, 1], f32.
  * golden: the model is run in float64 on the f32 inputs (ImageNet normalisation, edge
    padding to the multiple, crop back; see stereodrnet.infer) and the tensors are stored
    as f32.
Regenerating gives bit-identical files on the same machine and torch build (1 thread,
deterministic algorithms).
"""
from __future__ import annotations

import json
import os

import numpy as np
import torch
import torch.nn as nn

from . import REPO
from .export import export_model
from .stereodrnet import StereoDRNet, StereoDRNetConfig, infer, pad_to_multiple
from .stio import save_file  # deterministic bytes

DEFAULT_OUT = os.path.join(REPO, "tests", "data")

CASES = [
    dict(name="tiny_refine", width=64, height=48, seed=1, images=("astronaut", "coffee"),
         d_bg=3, d_fg=9,
         config=dict(maxdisp=32, refinement=True, feature_blocks=[1, 1, 2],
                     dilate_last_128=True)),
    dict(name="tiny_norefine", width=96, height=64, seed=2, images=("chelsea", "rocket"),
         d_bg=5, d_fg=14,
         config=dict(maxdisp=48, refinement=False, feature_blocks=[1, 1, 1],
                     dilate_last_128=True)),
]

GOLDEN_KEYS = ["features_left", "features_right", "cost_volume", "cost1", "cost2", "cost3",
               "disp1", "disp2", "disp3", "disp_refined", "occlusion_logit", "occlusion"]

# target output std of the convs without BN
TARGET_STD = {"pool.conv35": 1.0, "filter.head1": 3.0, "filter.head2": 3.0,
              "filter.head3": 3.0}
REFINE_TARGET = (4.0, 2.0)  # std of the residual R and of the occlusion logit


def f16_round(t: torch.Tensor) -> torch.Tensor:
    return t.to(torch.float16).to(t.dtype)


# --------------------------------------------------------------------------- inputs
def _texture(name: str) -> np.ndarray:
    import skimage.data
    img = getattr(skimage.data, name)().astype(np.float64) / 255.0
    if img.ndim == 2:
        img = np.stack([img] * 3, -1)
    img = img[..., :3]
    h, w = (img.shape[0] // 2) * 2, (img.shape[1] // 2) * 2
    img = img[:h, :w]
    return 0.25 * (img[0::2, 0::2] + img[1::2, 0::2] + img[0::2, 1::2] + img[1::2, 1::2])


def make_pair(case) -> tuple:
    """(left, right) float32 (3, H, W) in [0, 1]; left x matches right x - d."""
    w, h, dbg, dfg = case["width"], case["height"], case["d_bg"], case["d_fg"]
    rng = np.random.default_rng(case["seed"])
    bg, fg = _texture(case["images"][0]), _texture(case["images"][1])
    by, bx = 40, 30
    fy, fx = 50, 60
    # foreground rectangle in left-view coordinates
    r0, r1 = h // 4, h // 4 + h // 2
    c0, c1 = w // 3, w // 3 + w // 3

    def render(shift_bg, shift_fg):
        x = np.arange(w)
        img = bg[by:by + h][:, bx + x + shift_bg].copy()
        cols = x + shift_fg  # left-view column seen at this view's x
        inside = (cols >= c0) & (cols < c1)
        img[r0:r1, inside] = fg[fy + r0:fy + r1][:, fx + cols[inside]]
        return img

    left = render(0, 0)
    right = render(dbg, dfg)  # right(x) = left-scene(x + d)
    left = left + rng.normal(0, 0.01, left.shape)
    right = right + rng.normal(0, 0.01, right.shape)
    to = lambda a: np.ascontiguousarray(np.clip(a, 0, 1).transpose(2, 0, 1)).astype(np.float32)
    return to(left), to(right)


# --------------------------------------------------------------------------- weights
def randomize(model: StereoDRNet, left: torch.Tensor, right: torch.Tensor, seed: int):
    """Seeded random f16-exact weights with calibrated, perturbed BN statistics."""
    g = torch.Generator().manual_seed(seed)
    dt = next(model.parameters()).dtype

    def randn(*s):
        return torch.randn(*s, generator=g, dtype=torch.float64).to(dt)

    def rand(*s):
        return torch.rand(*s, generator=g, dtype=torch.float64).to(dt)

    names = {m: n for n, m in model.named_modules()}
    with torch.no_grad():
        for n, m in model.named_modules():
            if isinstance(m, (nn.Conv2d, nn.Conv3d, nn.ConvTranspose3d)):
                w = m.weight
                fan_in = w[0].numel() if not isinstance(m, nn.ConvTranspose3d) \
                    else w.shape[0] * w[0, 0].numel() / 8
                w.copy_(f16_round(randn(*w.shape) * (2.0 / fan_in) ** 0.5))
                if m.bias is not None:
                    m.bias.copy_(f16_round((rand(*m.bias.shape) - 0.5) * 0.2))
            elif isinstance(m, nn.modules.batchnorm._BatchNorm):
                c = m.num_features
                m.weight.copy_(f16_round(0.5 + rand(c)))
                m.bias.copy_(f16_round((rand(c) - 0.5) * 0.4))

    done = set()
    hooks = []

    def bn_pre(m, inp):
        if m in done:
            return
        x = inp[0]
        dims = [0] + list(range(2, x.dim()))
        mean, var = x.mean(dims), x.var(dims, unbiased=False)
        std = var.clamp(min=1e-6).sqrt()
        m.running_mean.copy_(f16_round(mean + 0.1 * std * randn(mean.numel())))
        m.running_var.copy_(f16_round(var.clamp(min=1e-4) * (0.8 + 0.45 * rand(var.numel()))))
        done.add(m)

    def rescale(target):
        def hook(m, inp, out):
            if m in done:
                return None
            dims = [0] + list(range(2, out.dim()))
            tg = torch.as_tensor(target, dtype=out.dtype)
            tg = tg.expand(out.shape[1])
            std = out.std(dims).clamp(min=1e-6)
            s = (tg / std).view(-1, *([1] * (m.weight.dim() - 1)))
            m.weight.mul_(s)
            m.weight.copy_(f16_round(m.weight))
            m.bias.mul_(s.flatten())
            m.bias.copy_(f16_round(m.bias))
            done.add(m)
            return m._conv_forward(inp[0], m.weight, m.bias)
        return hook

    for m in model.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            hooks.append(m.register_forward_pre_hook(bn_pre))
    for n, t in TARGET_STD.items():
        hooks.append(model.get_submodule(n).register_forward_hook(rescale(t)))
    if model.refine is not None:
        hooks.append(model.refine.conv14.register_forward_hook(rescale(list(REFINE_TARGET))))
    model.eval()
    with torch.no_grad():
        infer(model, left, right)
    for h in hooks:
        h.remove()
    # everything is f16-exact now
    for k, v in model.state_dict().items():
        if v.is_floating_point():
            assert torch.equal(v, f16_round(v)), k
    return model


def described(v) -> float:
    """A descriptive statistic for the metadata, to 6 significant digits: its last float64
    digits depend on the machine's vector code (the tensors, in deterministic single-thread
    float64, do not), and the files must regenerate bit-identically anywhere."""
    return float(f"{float(v):.6g}")


def softmax_stats(cost: torch.Tensor, maxdisp: int, hw) -> dict:
    up = torch.nn.functional.interpolate(cost, size=(maxdisp, *hw), mode="trilinear",
                                         align_corners=False)
    p = torch.softmax(-up, dim=2).amax(2)
    return dict(mean=described(p.mean()), min=described(p.min()), max=described(p.max()))


# --------------------------------------------------------------------------- main
def generate(case, out_dir: str, verbose: bool = True) -> dict:
    threads, det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    try:
        return _generate(case, out_dir, verbose)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(det)


def _generate(case, out_dir: str, verbose: bool) -> dict:
    torch.manual_seed(case["seed"])
    cfg = StereoDRNetConfig.from_dict(case["config"])
    left32, right32 = make_pair(case)
    left = torch.from_numpy(left32).double()[None]
    right = torch.from_numpy(right32).double()[None]
    model = StereoDRNet(cfg).double()
    randomize(model, left, right, case["seed"] + 1000)
    with torch.no_grad():
        out = infer(model, left, right, return_intermediates=True)
    h, w = case["height"], case["width"]
    ph, pw = pad_to_multiple(left, cfg.pad_multiple).shape[-2:]
    stats = {f"cost{k}": softmax_stats(out[f"cost{k}"], cfg.maxdisp, (ph, pw))
             for k in (1, 2, 3)}
    tensors = {"left": torch.from_numpy(left32), "right": torch.from_numpy(right32)}
    for k in GOLDEN_KEYS:
        if k in out:
            tensors[k] = out[k][0].to(torch.float32).contiguous()
    extra = {}
    if cfg.refinement:
        d3 = out["disp3"][0, 0]
        extra["refined_relu_clipped_fraction"] = described((out["disp_refined"][0, 0] == 0)
                                                           .double().mean())
        extra["refine_mean_abs_residual"] = described((out["disp_refined"][0, 0] - d3).abs().mean())
    wname = f"{case['name']}.weights.safetensors"
    gname = f"{case['name']}.golden.safetensors"
    os.makedirs(out_dir, exist_ok=True)
    export_model(model, os.path.join(out_dir, wname), half=True)
    meta = {"format": "drnet-wgpu-golden", "format_version": "1", "case": case["name"],
            "width": str(w), "height": str(h), "padded_width": str(pw),
            "padded_height": str(ph), "config": cfg.to_json(), "weights": wname,
            "seed": str(case["seed"]),
            "softmax_max_prob": json.dumps(stats, sort_keys=True),
            "stats": json.dumps(extra, sort_keys=True)}
    save_file(tensors, os.path.join(out_dir, gname), metadata=meta)
    if verbose:
        print(f"{case['name']}: {w}x{h} (padded {pw}x{ph}), config {cfg.to_json()}")
        for k, s in stats.items():
            print(f"  softmax max-prob {k}: mean {s['mean']:.3f} min {s['min']:.3f} "
                  f"max {s['max']:.3f}")
        for k in ("disp1", "disp2", "disp3", "disp_refined", "occlusion"):
            if k in tensors:
                t = tensors[k]
                print(f"  {k}: range [{float(t.min()):.3f}, {float(t.max()):.3f}] "
                      f"mean {float(t.mean()):.3f}")
        for k, v in extra.items():
            print(f"  {k}: {v:.4f}")
        for f in (wname, gname):
            print(f"  {f}: {os.path.getsize(os.path.join(out_dir, f))} bytes")
    return {"weights": wname, "golden": gname}

