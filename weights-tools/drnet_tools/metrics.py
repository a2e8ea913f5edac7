"""Disparity error metrics (numpy): the one implementation the evaluation, the model card and
the trainer's logs and validation use.

* ``metrics``: EPE (mean |d - gt|, px), bad-1/2/3 (% of pixels with error > 1/2/3 px) and
  D1 (% with error > 3 px and > 5 % of gt, as KITTI) over the pixels with a known gt;
* ``region_masks`` / ``region_metrics``: the same per kind of pixel (occluded, near a
  disparity edge, the rest) for pairs shipped without an occlusion mask;
* ``plane_phase_metrics``: the error by the gt's distance to the cost volume's planes.
"""
from __future__ import annotations

import numpy as np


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


def pixel_weighted_mean(rows):
    """metrics() of several pairs combined, each pixel counting once (the means weighted by n)."""
    keys = [k for k in rows[0] if k != "n"]
    n = np.array([r["n"] for r in rows], np.float64)
    return {k: float(np.nansum([r[k] * w for r, w in zip(rows, n)]) / max(n.sum(), 1)) for k in keys} | {
        "n": int(n.sum()), "pairs": len(rows)}
