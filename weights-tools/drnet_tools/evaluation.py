"""Accuracy of StereoDRNet weights (and of OpenCV StereoSGBM) for the model card.

Test sets:
* ``synth``: held-out synthetic scenes from synth.py, seeds TEST_SEED_BASE.. (disjoint from
  the training seeds and from the validation seeds used during training);
  metrics on All (every pixel with 0 <= gt < maxdisp) and Noc (also not occluded).
* ``motorcycle``: the Middlebury 2014 "Motorcycle" pair shipped with scikit-image
  (``skimage.data.stereo_motorcycle()``, 741x500, GT +inf = unknown; every pixel with a
  finite GT counts). Never used for training.
* ``aloe``: the Middlebury 2006 "Aloe" pair bundled in ``samples/aloe`` (OpenCV's sample
  data), at Middlebury's third size (427x370, GT 14-70 px; ``datasets.aloe()``). Never used
  for training or for choosing any setting before the engine's ``--scale`` existed.

Metrics: EPE (mean |d - gt|, px), bad-1/2/3 (% of pixels with error > 1/2/3 px),
D1 (% with error > 3 px and > 5 % of gt, as KITTI).

Methods:
* a weight file (``--weights W.safetensors``, as export.py writes) or a training checkpoint
  (``--ckpt ckpt_latest.pt``): refined left disparity (d3's left channel when the config has
  no refinement); inputs padded bottom/right to a multiple of 32 (edge replicate) and the
  output cropped back; with ``--mode-window PX`` also the same network with the regression
  averaged only within PX of the most likely disparity (the engine's ``--mode-window``);
  with ``--subpixel`` also each of those through the sub-pixel refinement by block matching
  (the engine's ``--subpixel``, ``subpixel_refine()``); with ``--median R`` also each of
  those through the joint weighted median filter of radius R guided by the left image (the
  engine's ``--median``, ``weighted_median()``; after the refinement where both are on);
  with ``--scale S`` every network on the pairs resized by S (the engine's ``--scale``,
  ``resize()``; the post-processing at that size; real pairs only when S > 1);
* ``--sgbm``: cv2.StereoSGBM (parameters in ``sgbm()``: block 5, P1/P2 = 8/32 x 3 x 5^2,
  3-way mode, disparity range = the synthetic set's maxdisp, 64 on Motorcycle, 80 on Aloe); pixels SGBM leaves invalid are
  filled row-wise with the smaller (farther) of the nearest valid disparities to the left
  and right ("holes filled"); the density before filling is reported too.

Command line: ``python3 weights-tools/evaluate.py``.
"""
from __future__ import annotations

import time

import numpy as np

from . import datasets, synth
from .engine_ops import (AUTO_SCALES, auto_scale_allows, lr_consistency, network_size, resize, subpixel_refine,
                         weighted_median)
from .metrics import metrics, pixel_weighted_mean, plane_phase_metrics, region_masks, region_metrics
from .synth import TEST_SEED_BASE


# ----------------------------------------------------------------------------- SGBM

def fill_holes(disp, valid):
    """Row-wise fill of invalid pixels with min(nearest valid to the left, to the right)."""
    H, W = disp.shape
    idx = np.where(valid, np.arange(W)[None, :], -1)
    left_idx = np.maximum.accumulate(idx, axis=1)
    idx_r = np.where(valid, np.arange(W)[None, :], W)
    right_idx = np.minimum.accumulate(idx_r[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(H)[:, None]
    big = np.float32(1e9)
    lv = np.where(left_idx >= 0, disp[rows, np.clip(left_idx, 0, W - 1)], big)
    rv = np.where(right_idx < W, disp[rows, np.clip(right_idx, 0, W - 1)], big)
    fill = np.minimum(lv, rv)
    fill = np.where(fill >= big, 0.0, fill)
    return np.where(valid, disp, fill).astype(np.float32)


def sgbm(left01, right01, num_disp=96, block=5):
    """OpenCV StereoSGBM on 8-bit RGB; returns (filled disparity, valid-before-fill mask)."""
    import cv2

    num_disp = int(np.ceil(num_disp / 16.0) * 16)
    l8 = (np.clip(left01, 0, 1) * 255 + 0.5).astype(np.uint8)[:, :, ::-1]
    r8 = (np.clip(right01, 0, 1) * 255 + 0.5).astype(np.uint8)[:, :, ::-1]
    s = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num_disp, blockSize=block,
                              P1=8 * 3 * block * block, P2=32 * 3 * block * block, disp12MaxDiff=1,
                              uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                              preFilterCap=63, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    d = s.compute(l8, r8).astype(np.float32) / 16.0
    valid = d >= 0
    return fill_holes(d, valid), valid


def load_network(weights=None, ckpt=None, device="cpu"):
    import torch

    from .export import load_safetensors
    from .stereodrnet import StereoDRNet, StereoDRNetConfig

    if weights:
        cfg, model = load_safetensors(weights)
    else:
        ck = torch.load(ckpt, map_location="cpu", weights_only=False)
        cfg = StereoDRNetConfig.from_dict(ck["config"])
        model = StereoDRNet(cfg)
        model.load_state_dict(ck["model"])
    return cfg, model.to(device).eval()


HEADS = ("disp1", "disp2", "disp3", "disp_refined")
RIGHT_D3 = "disp3_right"


def run_heads(model, left01, right01, device="cpu", mode_window=None, right_view=False):
    """Every disparity the network gives for the left view: the three hourglass heads d1..d3
    (their left channel) and, with refinement, the refined one; with `right_view` also d3's
    right-view channel (RIGHT_D3). name -> (H, W) numpy.
    mode_window: the regression's mode window (stereodrnet.regress_disparity), None = the paper's."""
    import torch

    from .stereodrnet import infer

    with torch.no_grad():
        l = torch.from_numpy(np.ascontiguousarray(left01.transpose(2, 0, 1)))[None].to(device)
        r = torch.from_numpy(np.ascontiguousarray(right01.transpose(2, 0, 1)))[None].to(device)
        out = infer(model, l, r, mode_window=mode_window)
        heads = {k: out[k][0, 0].float().cpu().numpy() for k in HEADS if k in out}
        if right_view:
            heads[RIGHT_D3] = out["disp3"][0, 1].float().cpu().numpy()
        return heads


def answer(heads):
    """The network's answer among run_heads(): the refined disparity (d3 without refinement)."""
    return heads.get("disp_refined", heads["disp3"])


def run_network(model, left01, right01, device="cpu", mode_window=None):
    return answer(run_heads(model, left01, right01, device, mode_window))


class NetworkMethod:
    """A method for evaluate(): the network's answer, with every head of the last pair kept
    in `heads` (at the input size), so evaluate() scores each stage on Motorcycle from the
    same run. As the engine: at `scale` the pair is resized to network_size() first, the
    post-processing runs at that size, and the disparities are resized back times w / w'.
    `scale="auto"` is the engine's ``--scale auto``: the network at each of AUTO_SCALES that
    auto_scale_allows(), keeping the answer whose d3 has the smallest lr_consistency();
    `chosen` is then the scale each pair got, in order, and `trials` each pair's list of
    (scale, left-right inconsistency) in the order they ran."""

    def __init__(self, model, device="cpu", mode_window=None, median=None, subpixel=False, scale=1.0):
        self.model, self.device, self.mode_window, self.median, self.subpixel = model, device, mode_window, median, subpixel
        self.scale = scale
        self.heads = None
        self.chosen, self.trials = [], []

    def at(self, left01, right01, scale, right_view=False):
        """(answer, heads) at `scale`, both at the input size (heads with RIGHT_D3 when `right_view`)."""
        h, w = left01.shape[:2]
        fh, fw = network_size(h, w, scale)
        if (fh, fw) != (h, w):
            left01, right01 = resize(left01, fh, fw), resize(right01, fh, fw)
        heads = run_heads(self.model, left01, right01, self.device, self.mode_window, right_view)
        d = answer(heads)
        if self.subpixel:
            d = subpixel_refine(d, left01, right01)
        if self.median is not None:
            d = weighted_median(d, left01, self.median)
        back = (lambda x: x) if (fh, fw) == (h, w) else (lambda x: resize(x, h, w) * np.float32(w / fw))
        return back(d), {k: back(v) for k, v in heads.items()}

    def __call__(self, left01, right01, maxdisp_hint=None):
        if self.scale != "auto":
            d, self.heads = self.at(left01, right01, self.scale)
            return d, None

        def run(s):
            d, heads = self.at(left01, right01, s, right_view=True)
            return lr_consistency(heads["disp3"], heads.pop(RIGHT_D3)), d, heads, s

        best = run(AUTO_SCALES[0])
        first, trials = best[1], [(best[3], best[0])]
        for s in AUTO_SCALES[1:]:
            if auto_scale_allows(s, first, self.model.cfg.maxdisp):
                r = run(s)
                trials.append((s, r[0]))
                best = r if r[0] < best[0] else best
        _, d, self.heads, s = best
        self.chosen.append(s)
        self.trials.append(trials)
        return d, None


# The real pairs evaluate() scores: name (= its loader in datasets) -> SGBM's disparity range.
REAL_PAIRS = {"motorcycle": 64, "aloe": 80}


def evaluate(methods, synth_count=50, synth_hw=(256, 512), synth_maxdisp=96, motorcycle=True,
             motorcycle_ndisp=REAL_PAIRS["motorcycle"], aloe=True):
    """methods: dict name -> callable(left01, right01, maxdisp_hint) -> (disp, valid or None);
    a NetworkMethod also gets its heads scored on the real pairs. A NetworkMethod at a fixed
    scale over 1 skips the synthetic set: its disparities span the whole [0, maxdisp), which
    the scale would push out of the network's range (the automatic scale checks that itself)."""
    res = {}
    if synth_count > 0:
        synth_methods = {k: fn for k, fn in methods.items() if getattr(fn, "scale", 1.0) == "auto" or getattr(fn, "scale", 1.0) <= 1.0}
        per = {name: {"all": [], "noc": []} for name in synth_methods}
        dens = {name: [] for name in synth_methods}
        for i in range(synth_count):
            s = synth.generate(TEST_SEED_BASE + i, synth_hw[0], synth_hw[1], synth_maxdisp)
            for name, fn in synth_methods.items():
                d, valid = fn(s["left"], s["right"], synth_maxdisp)
                per[name]["all"].append(metrics(d, s["disp_left"], maxdisp=synth_maxdisp))
                per[name]["noc"].append(metrics(d, s["disp_left"], ~s["occ_left"], maxdisp=synth_maxdisp))
                if valid is not None:
                    dens[name].append(float(valid.mean() * 100))
        for name in synth_methods:
            res.setdefault(name, {})["synth_all"] = pixel_weighted_mean(per[name]["all"])
            res[name]["synth_noc"] = pixel_weighted_mean(per[name]["noc"])
            if dens[name]:
                res[name]["synth_density_before_fill"] = float(np.mean(dens[name]))
    pairs = [("motorcycle", motorcycle_ndisp)] * bool(motorcycle) + [("aloe", REAL_PAIRS["aloe"])] * bool(aloe)
    for key, ndisp in pairs:
        l, r, gt = getattr(datasets, key)()
        masks = region_masks(gt)
        for name, fn in methods.items():
            t = time.time()
            d, valid = fn(l, r, ndisp)
            res.setdefault(name, {})[key] = metrics(d, gt) | {"seconds": round(time.time() - t, 2)}
            res[name][f"{key}_regions"] = region_metrics(d, gt, masks)
            res[name][f"{key}_plane_phase"] = plane_phase_metrics(d, gt, masks["interior"])
            if isinstance(fn, NetworkMethod):
                res[name][f"{key}_heads"] = {k: metrics(h, gt) for k, h in fn.heads.items()}
            if valid is not None:
                res[name][f"{key}_density_before_fill"] = float(valid[np.isfinite(gt)].mean() * 100)
    return res


def to_markdown(res):
    lines = ["| method | set | EPE (px) | bad-1 (%) | bad-2 (%) | bad-3 (%) | D1 (%) |",
             "|---|---|---|---|---|---|---|"]

    def row(name, label, m):
        lines.append(f"| {name} | {label} | {m['epe']:.3f} | {m['bad1']:.2f} | {m['bad2']:.2f} | "
                     f"{m['bad3']:.2f} | {m['d1']:.2f} |")

    for name, sets in res.items():
        for set_name in ("synth_all", "synth_noc", *REAL_PAIRS):
            if set_name in sets:
                row(name, set_name, sets[set_name])
        for pair in REAL_PAIRS:
            for head, m in sets.get(f"{pair}_heads", {}).items():
                row(name, f"{pair}, head {head}", m)
            for region, m in sets.get(f"{pair}_regions", {}).items():
                row(name, f"{pair} {region}", m)
    phases = {name: sets["motorcycle_plane_phase"] for name, sets in res.items() if "motorcycle_plane_phase" in sets}
    if phases:
        lines += ["", "| method | Motorcycle interior, px from a cost-volume plane | EPE (px) | GT share (%) | "
                      "prediction share (%) |", "|---|---|---|---|---|"]
        for name, rows in phases.items():
            for b in rows:
                lines.append(f"| {name} | {b['lo']:.1f}-{b['hi']:.1f} | {b['epe']:.3f} | {b['gt_share']:.1f} | "
                             f"{b['pred_share']:.1f} |")
    return "\n".join(lines)
