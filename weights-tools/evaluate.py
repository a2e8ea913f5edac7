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

Example:
    python weights-tools/evaluate.py --sgbm --weights weights/stereodrnet.safetensors \
        --synth-count 50 --threads 1 --markdown
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

TEST_SEED_BASE = 1_000_000  # same as train.TEST_SEED_BASE


def metrics(pred, gt, mask=None, maxdisp=None):
    """EPE, bad-1/2/3 and D1 (numpy) over finite gt (and mask, and gt < maxdisp)."""
    pred = np.asarray(pred, np.float64)
    gt = np.asarray(gt, np.float64)
    m = np.isfinite(gt) & (gt >= 0)
    if maxdisp is not None:
        m &= gt < maxdisp
    if mask is not None:
        m &= mask
    e = np.abs(pred[m] - gt[m])
    g = gt[m]
    if e.size == 0:
        return {k: float("nan") for k in ("epe", "bad1", "bad2", "bad3", "d1")} | {"n": 0}
    return {"epe": float(e.mean()), "bad1": float((e > 1).mean() * 100), "bad2": float((e > 2).mean() * 100),
            "bad3": float((e > 3).mean() * 100), "d1": float(((e > 3) & (e > 0.05 * g)).mean() * 100),
            "n": int(m.sum())}


def left_occlusion_from_gt(gt):
    """Pixels of the left view with no match in the right one, from the left disparity alone
    (for pairs shipped without a mask): x is occluded when some pixel further right lands at
    least 1 px left of x's match (x' - d(x') <= x - d(x) - 1, x' > x), or when its match falls
    outside the right image (x - d(x) < 0). Unknown gt: False."""
    fin = np.isfinite(gt)
    g = np.where(fin, gt, 0.0)
    H, W = g.shape
    xs = np.arange(W)[None, :] - g
    right_min = np.minimum.accumulate(xs[:, ::-1], axis=1)[:, ::-1]
    after = np.concatenate([right_min[:, 1:], np.full((H, 1), np.inf)], axis=1)
    return ((after <= xs - 1) | (xs < 0)) & fin


def disparity_edges_near(gt, radius=3, step=2.0):
    """Pixels within `radius` px (square neighbourhood) of a disparity edge of gt: a jump of
    more than `step` px between 4-neighbours with known gt."""
    fin = np.isfinite(gt)
    g = np.where(fin, gt, 0.0)
    e = np.zeros(g.shape, bool)
    jx = (np.abs(np.diff(g, axis=1)) > step) & fin[:, 1:] & fin[:, :-1]
    jy = (np.abs(np.diff(g, axis=0)) > step) & fin[1:, :] & fin[:-1, :]
    e[:, 1:] |= jx
    e[:, :-1] |= jx
    e[1:, :] |= jy
    e[:-1, :] |= jy
    H, W = g.shape
    p = np.pad(e, radius)
    near = np.zeros_like(e)
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            near |= p[dy:dy + H, dx:dx + W]
    return near


def region_masks(gt):
    """The kinds of pixel of a pair without an occlusion mask: occluded (from the gt,
    left_occlusion_from_gt), non-occluded within 3 px of a disparity edge, and the
    non-occluded rest ("interior")."""
    occ = left_occlusion_from_gt(gt)
    near = disparity_edges_near(gt)
    return {"occluded": occ, "edges": ~occ & near, "interior": ~occ & ~near}


def region_metrics(pred, gt, masks=None):
    """metrics() over each of region_masks(gt) (pass them in when they are already made)."""
    masks = region_masks(gt) if masks is None else masks
    return {k: metrics(pred, gt, m) for k, m in masks.items()}


PLANE_BINS = (0.0, 0.5, 1.0, 1.5, 2.0)


def plane_distance(d, factor=4):
    """Distance (px, 0..factor/2) from disparity d to the nearest plane of the network's
    cost volume: the volume has one plane per `factor` px of disparity and is upsampled
    trilinearly with align_corners=False, so plane k sits at d = factor*k + (factor-1)/2."""
    u = (np.asarray(d, np.float64) - (factor - 1) / 2.0) / factor
    with np.errstate(invalid="ignore"):  # unknown (inf) gt gives nan, never counted
        return np.abs(u - np.round(u)) * factor


def plane_phase_metrics(pred, gt, mask=None, factor=4):
    """Sub-pixel behaviour against the cost volume's plane grid ("pixel locking"): for bins of
    the gt's distance to the nearest plane (PLANE_BINS), the EPE there, and the share of the
    *predictions* that fall in each bin. An unbiased estimator has flat EPE and shares equal to
    the gt's; a locked one has its predictions piled in the first bin and its EPE growing with
    the distance."""
    pred = np.asarray(pred, np.float64)
    gt = np.asarray(gt, np.float64)
    m = np.isfinite(gt) & (gt >= 0)
    if mask is not None:
        m &= mask
    dg = plane_distance(gt, factor)
    dp = plane_distance(pred, factor)
    out = []
    for lo, hi in zip(PLANE_BINS[:-1], PLANE_BINS[1:]):
        last = hi == PLANE_BINS[-1]
        sg = m & (dg >= lo) & ((dg <= hi) if last else (dg < hi))
        sp = m & (dp >= lo) & ((dp <= hi) if last else (dp < hi))
        e = np.abs(pred[sg] - gt[sg])
        out.append({"lo": lo, "hi": hi, "epe": float(e.mean()) if e.size else float("nan"),
                    "gt_share": float(sg.sum() / max(m.sum(), 1) * 100),
                    "pred_share": float(sp.sum() / max(m.sum(), 1) * 100)})
    return out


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


# ----------------------------------------------------------------------------- network

def load_network(weights=None, ckpt=None, device="cpu"):
    import torch
    from stereodrnet import StereoDRNet, StereoDRNetConfig

    if weights:
        import export

        cfg, model = export.load_safetensors(weights)
    else:
        ck = torch.load(ckpt, map_location="cpu", weights_only=False)
        cfg = StereoDRNetConfig.from_dict(ck["config"])
        model = StereoDRNet(cfg)
        model.load_state_dict(ck["model"])
    return cfg, model.to(device).eval()


HEADS = ("disp1", "disp2", "disp3", "disp_refined")


def run_heads(model, left01, right01, device="cpu", mode_window=None):
    """Every disparity the network gives for the left view: the three hourglass heads d1..d3
    (their left channel) and, with refinement, the refined one. name -> (H, W) numpy.
    mode_window: the regression's mode window (stereodrnet.regress_disparity), None = the paper's."""
    import torch
    from stereodrnet import infer

    with torch.no_grad():
        l = torch.from_numpy(np.ascontiguousarray(left01.transpose(2, 0, 1)))[None].to(device)
        r = torch.from_numpy(np.ascontiguousarray(right01.transpose(2, 0, 1)))[None].to(device)
        out = infer(model, l, r, mode_window=mode_window)
        return {k: out[k][0, 0].float().cpu().numpy() for k in HEADS if k in out}


def answer(heads):
    """The network's answer among run_heads(): the refined disparity (d3 without refinement)."""
    return heads.get("disp_refined", heads["disp3"])


def run_network(model, left01, right01, device="cpu", mode_window=None):
    return answer(run_heads(model, left01, right01, device, mode_window))


# The engine's median filter (src/ops/median.rs): at most 11 x 11 samples.
MEDIAN_MAX_N = 5
MEDIAN_SIGMA_COLOR = 0.1


def median_grid(radius):
    """(step between samples in px, samples either side, sigma_space) of the filter of `radius`."""
    step = -(-radius // MEDIAN_MAX_N)
    return step, radius // step, 0.7 * radius


def weighted_median(disp, left01, radius):
    """The engine's joint weighted median filter (``drnet-wgpu --median``): per pixel p the
    samples q = p + step (i, j), |i|, |j| <= n, inside the image, weighted
    exp(-|I(q) - I(p)|^2 / (2 0.1^2) - |q - p|^2 / (2 (0.7 radius)^2)) (I = RGB in [0, 1]);
    the answer is the smallest sample whose cumulative weight, samples sorted by value,
    reaches half the total. disp (H, W), left01 (H, W, 3) -> (H, W) float32."""
    import torch
    import torch.nn.functional as F

    step, n, ss = median_grid(radius)
    h, w = disp.shape
    k = 2 * n + 1
    pad = n * step
    unfold = lambda x: F.unfold(x, k, dilation=step, padding=pad)[0]
    d = unfold(torch.from_numpy(np.ascontiguousarray(disp, np.float32))[None, None])  # (k*k, HW)
    img = torch.from_numpy(np.ascontiguousarray(left01, np.float32)).permute(2, 0, 1)[None]
    e2 = ((unfold(img).view(3, k * k, h * w) - img[0].reshape(3, 1, h * w)) ** 2).sum(0)
    off = (torch.arange(k) - n) * step
    r2 = (off[:, None] ** 2 + off[None, :] ** 2).float().reshape(-1, 1)
    wt = torch.exp(-(e2 / (2 * MEDIAN_SIGMA_COLOR ** 2) + r2 / (2 * ss * ss)))
    wt = wt * unfold(torch.ones(1, 1, h, w))  # samples outside the image weigh 0
    ds, idx = d.sort(0)
    cum = wt.gather(0, idx).double().cumsum(0)
    j = (cum < cum[-1:] / 2).sum(0, keepdim=True)
    return ds.gather(0, j).view(h, w).numpy()


# The engine's sub-pixel refinement (src/ops/subpixel.rs).
SUBPIXEL_RADIUS = 4        # 9 x 9 window
SUBPIXEL_CURVATURE = 0.05  # least c(-1) - 2 c(0) + c(+1) to take the step
SUBPIXEL_TEXTURE = 1e-4    # least variance of the left window's grey (in [0, 1] units)
GREY = (0.299, 0.587, 0.114)


def subpixel_refine(disp, left01, right01):
    """The engine's sub-pixel refinement (``drnet-wgpu --subpixel``): block matching around
    the network's disparity d, as block matchers refine theirs. Grey images L, R (GREY
    weights). For pixel p, each q of the 9 x 9 window around p inside the image is matched
    at p's disparity: R is sampled (linearly) at x_q - d(p) - o for o = -1, 0, +1, and q
    counts only when all three lie inside (floor(x_q - d(p)) in 1..w-3). The cost
    c(o) = 1 - ZNCC of L and those samples over the counted window. Where p counts, the
    window's L variance exceeds SUBPIXEL_TEXTURE and the costs are convex
    (c(-1) - 2 c(0) + c(1) > SUBPIXEL_CURVATURE), d(p) moves to the parabola's vertex, at
    most 1 px; elsewhere it stays. disp (H, W), left01/right01 (H, W, 3) -> (H, W) float32."""
    d = np.asarray(disp, np.float64)
    h, w = d.shape
    g = np.asarray(GREY, np.float64)
    L = np.asarray(left01, np.float64) @ g
    R = np.asarray(right01, np.float64) @ g
    ys, xs = np.mgrid[0:h, 0:w]
    fx = np.floor(xs - d)
    f = xs - d - fx
    n = sl = sll = 0.0
    sums = {o: [0.0, 0.0, 0.0] for o in (-1, 0, 1)}  # o -> [sum R, sum R^2, sum L R]
    r = SUBPIXEL_RADIUS
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            qy, qx, x0 = ys + dy, xs + dx, fx + dx
            m = ((qy >= 0) & (qy < h) & (qx >= 0) & (qx < w) & (x0 >= 1) & (x0 <= w - 3)).astype(np.float64)
            qy = np.clip(qy, 0, h - 1)
            x0 = np.clip(x0, 1, w - 3).astype(np.int64)
            l = L[qy, np.clip(qx, 0, w - 1)]
            t = [R[qy, x0 + k] for k in (-1, 0, 1, 2)]
            n, sl, sll = n + m, sl + m * l, sll + m * l * l
            # disparity d + o samples x - d - o: o = +1 -> texels x0-1, x0; 0 -> x0, x0+1; -1 -> x0+1, x0+2
            for o, acc in sums.items():
                v = t[1 - o] * (1 - f) + t[2 - o] * f
                acc[0], acc[1], acc[2] = acc[0] + m * v, acc[1] + m * v * v, acc[2] + m * l * v
    n = np.maximum(n, 1)
    mL = sl / n
    vL = sll / n - mL ** 2
    cost = {}
    for o, (sr, srr, slr) in sums.items():
        mR = sr / n
        cost[o] = 1 - (slr / n - mL * mR) / np.sqrt(np.maximum(vL * (srr / n - mR ** 2), 1e-8))
    den = cost[-1] - 2 * cost[0] + cost[1]
    take = (fx >= 1) & (fx <= w - 3) & (vL > SUBPIXEL_TEXTURE) & (den > SUBPIXEL_CURVATURE)
    step = np.clip((cost[-1] - cost[1]) / (2 * np.where(take, den, 1)), -1, 1)
    return np.where(take, d + step, d).astype(np.float32)


def _resize_matrix(n, m):
    """(n, m) weights resizing m samples to n along an axis, as the engine does
    (src/reference/image.rs: resize): output x at source position c = (x + 0.5) m / n - 0.5
    takes the samples i with |i - c| < r, r = max(1, m / n), weighted 1 - |i - c| / r,
    indices clamped to 0..m-1, rows normalised. Identity when n = m."""
    r = max(1.0, m / n)
    A = np.zeros((n, m))
    for x in range(n):
        c = (x + 0.5) * m / n - 0.5
        for i in range(int(np.floor(c - r)) + 1, int(np.ceil(c + r))):
            A[x, min(max(i, 0), m - 1)] += max(0.0, 1.0 - abs(i - c) / r)
    return A / A.sum(1, keepdims=True)


def resize(img, h, w):
    """(H, W) or (H, W, C) float -> (h, w[, C]) float32 by the engine's triangle filter
    (linear interpolation when enlarging, antialiased when shrinking; a copy at equal size)."""
    a = np.asarray(img, np.float64)
    Ay, Ax = _resize_matrix(h, a.shape[0]), _resize_matrix(w, a.shape[1])
    rows = np.tensordot(Ay, a, axes=(1, 0))  # (h, W[, C])
    return np.moveaxis(np.tensordot(Ax, rows, axes=(1, 1)), 0, 1).astype(np.float32)


def network_size(h, w, scale):
    """The engine's network size for an h x w pair at `scale` (src/engine.rs: network_size):
    each side times the scale (an f32 there) rounded half away from zero (as Rust's round;
    Python's round() would take 640.5 to 640), at least 1."""
    s32 = float(np.float32(scale))
    side = lambda n: max(1, int(np.floor(n * s32 + 0.5)))
    return side(h), side(w)


class NetworkMethod:
    """A method for evaluate(): the network's answer, with every head of the last pair kept
    in `heads` (at the input size), so evaluate() scores each stage on Motorcycle from the
    same run. As the engine: at `scale` the pair is resized to network_size() first, the
    post-processing runs at that size, and the disparities are resized back times w / w'."""

    def __init__(self, model, device="cpu", mode_window=None, median=None, subpixel=False, scale=1.0):
        self.model, self.device, self.mode_window, self.median, self.subpixel = model, device, mode_window, median, subpixel
        self.scale = scale
        self.heads = None

    def __call__(self, left01, right01, maxdisp_hint=None):
        h, w = left01.shape[:2]
        fh, fw = network_size(h, w, self.scale)
        if (fh, fw) != (h, w):
            left01, right01 = resize(left01, fh, fw), resize(right01, fh, fw)
        heads = run_heads(self.model, left01, right01, self.device, self.mode_window)
        d = answer(heads)
        if self.subpixel:
            d = subpixel_refine(d, left01, right01)
        if self.median is not None:
            d = weighted_median(d, left01, self.median)
        back = (lambda x: x) if (fh, fw) == (h, w) else (lambda x: resize(x, h, w) * np.float32(w / fw))
        self.heads = {k: back(v) for k, v in heads.items()}
        return back(d), None


# ----------------------------------------------------------------------------- evaluation

def _mean(rows):
    keys = [k for k in rows[0] if k != "n"]
    # pixel-weighted means over the set (every pixel counts once)
    n = np.array([r["n"] for r in rows], np.float64)
    return {k: float(np.nansum([r[k] * w for r, w in zip(rows, n)]) / max(n.sum(), 1)) for k in keys} | {
        "n": int(n.sum()), "pairs": len(rows)}


# The real pairs evaluate() scores: name (= its loader in datasets) -> SGBM's disparity range.
REAL_PAIRS = {"motorcycle": 64, "aloe": 80}


def evaluate(methods, synth_count=50, synth_hw=(256, 512), synth_maxdisp=96, motorcycle=True,
             motorcycle_ndisp=REAL_PAIRS["motorcycle"], aloe=True):
    """methods: dict name -> callable(left01, right01, maxdisp_hint) -> (disp, valid or None);
    a NetworkMethod also gets its heads scored on the real pairs. A NetworkMethod at a scale
    over 1 skips the synthetic set: its disparities span the whole [0, maxdisp), which the
    scale would push out of the network's range."""
    import synth
    import datasets

    res = {}
    if synth_count > 0:
        synth_methods = {k: fn for k, fn in methods.items() if getattr(fn, "scale", 1.0) <= 1.0}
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
            res.setdefault(name, {})["synth_all"] = _mean(per[name]["all"])
            res[name]["synth_noc"] = _mean(per[name]["noc"])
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


def main(argv=None):
    p = argparse.ArgumentParser(description="Evaluate StereoDRNet weights and SGBM (EPE, bad-1/2/3, D1)")
    p.add_argument("--weights", action="append", default=[], help=".safetensors (repeatable)")
    p.add_argument("--ckpt", action="append", default=[], help="training checkpoint (repeatable)")
    p.add_argument("--sgbm", action="store_true", help="include OpenCV StereoSGBM")
    p.add_argument("--synth-count", type=int, default=50)
    p.add_argument("--synth-size", type=int, nargs=2, default=[256, 512], metavar=("H", "W"))
    p.add_argument("--synth-maxdisp", type=int, default=96)
    p.add_argument("--no-motorcycle", action="store_true")
    p.add_argument("--motorcycle-ndisp", type=int, default=64,
                   help="SGBM disparity range on Motorcycle (GT spans 7..60 px)")
    p.add_argument("--no-aloe", action="store_true")
    p.add_argument("--scale", type=float, default=1.0, metavar="S",
                   help="run each network on the pairs resized by S, as drnet-wgpu --scale (over 1: real pairs only)")
    p.add_argument("--mode-window", type=int, default=None, metavar="PX",
                   help="also each network with the mode-window regression of radius PX (row '... +-PX')")
    p.add_argument("--median", type=int, default=None, metavar="R",
                   help="also each of those through the weighted median filter of radius R (rows '... median R')")
    p.add_argument("--subpixel", action="store_true",
                   help="also each of those with the sub-pixel refinement first (rows '... subpixel [median R]')")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    a = p.parse_args(argv)
    if a.threads > 0:
        import cv2
        import torch

        torch.set_num_threads(a.threads)
        cv2.setNumThreads(a.threads)
    methods = {}
    if a.sgbm:
        methods["SGBM"] = lambda l, r, md: sgbm(l, r, md)
    for kind, paths in (("weights", a.weights), ("ckpt", a.ckpt)):
        for pth in paths:
            cfg, model = load_network(**{kind: pth}, device=a.device)
            name = os.path.basename(pth)
            variants = [(name, None)] + ([(f"{name} +-{a.mode_window}", a.mode_window)] if a.mode_window is not None else [])
            for label, mw in variants:
                for sp in (False, True) if a.subpixel else (False,):
                    lab = label + (" subpixel" if sp else "")
                    if a.scale != 1.0:
                        lab += f" x{a.scale:g}"
                    methods[lab] = NetworkMethod(model, a.device, mw, subpixel=sp, scale=a.scale)
                    if a.median is not None:
                        methods[f"{lab} median {a.median}"] = NetworkMethod(model, a.device, mw, a.median, sp, a.scale)
    if not methods:
        p.error("nothing to evaluate: give --sgbm and/or --weights/--ckpt")
    res = evaluate(methods, a.synth_count, tuple(a.synth_size), a.synth_maxdisp, not a.no_motorcycle,
                   a.motorcycle_ndisp, not a.no_aloe)
    print(json.dumps(res, indent=1))
    if a.markdown:
        print(to_markdown(res))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
    return res


if __name__ == "__main__":
    main()
