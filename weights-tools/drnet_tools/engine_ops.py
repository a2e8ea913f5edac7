"""What the engine does around the network, mirrored for the evaluation: ``--scale``
(``network_size``, ``resize``), ``--scale auto`` (``AUTO_SCALES``, ``auto_scale_allows``,
``lr_consistency``), ``--subpixel`` (``subpixel_refine``) and ``--median``
(``weighted_median``). Each follows the engine's definition (src/engine.rs, src/ops/,
src/reference/); tests/test_engine_ops.py runs the engine's binary on a seeded pair and
checks these against its output.
"""
from __future__ import annotations

import numpy as np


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


# The engine's automatic scale (src/engine.rs: AUTO_SCALES, Engine::with_auto_scale): the network
# runs at each candidate the disparity range allows and the answer with the smallest
# left-right inconsistency of d3 is kept (the first candidate on a tie).
AUTO_SCALES = (1.0, 1.5)
AUTO_QUANTILE = 0.995  # of the first candidate's answer: its disparity range
AUTO_MARGIN = 4.0      # px below maxdisp (one plane of the cost volume)


def lower_quantile(x, q):
    """The engine's quantile: the value of rank floor(q (n - 1)) of the sorted values."""
    v = np.sort(np.asarray(x, np.float32).ravel())
    return float(v[int(np.floor(q * (v.size - 1)))])


def auto_scale_allows(scale, first_answer, maxdisp):
    """Whether the automatic scale runs candidate `scale`, given the first candidate's (scale 1)
    answer at the input size: `scale` times its AUTO_QUANTILE quantile must stay at or under
    maxdisp - AUTO_MARGIN, so the enlarged pair's disparities stay inside the network's range."""
    return scale * lower_quantile(first_answer, AUTO_QUANTILE) <= maxdisp - AUTO_MARGIN


def _lr_match(disp_left, disp_right):
    """|dL - dR(x - dL)| (float64, dR sampled linearly along the row) for every left pixel, and
    where its match x - dL lies in [0, w - 1] (src/metrics.rs: for_each_lr_match)."""
    dl = np.asarray(disp_left, np.float64)
    dr = np.asarray(disp_right, np.float64)
    h, w = dl.shape
    xr = np.arange(w)[None, :] - dl
    ok = (xr >= 0) & (xr <= w - 1)
    x0 = np.clip(np.floor(np.where(ok, xr, 0)), 0, w - 1).astype(np.int64)
    x1 = np.minimum(x0 + 1, w - 1)
    f = np.clip(xr - x0, 0, 1)
    rows = np.arange(h)[:, None]
    v = dr[rows, x0] * (1 - f) + dr[rows, x1] * f
    return np.abs(dl - v), ok


def lr_consistency(disp_left, disp_right):
    """The automatic scale's criterion (src/engine/auto_scale.rs: lr_consistency): the mean over
    the left pixels whose match x - dL lies in [0, w - 1] of |dL - dR(x - dL)|, dR sampled
    linearly along the row; +inf when no pixel counts. disp_left, disp_right (H, W) in px."""
    err, ok = _lr_match(disp_left, disp_right)
    return float(err[ok].mean()) if ok.any() else float("inf")


def lr_discrepancy(disp_left, disp_right):
    """The left-right check per pixel (src/metrics.rs: lr_discrepancy): |dL - dR(x - dL)|, +inf
    where the match leaves [0, w - 1] or the value is not finite. (H, W) float64."""
    err, ok = _lr_match(disp_left, disp_right)
    return np.where(ok & np.isfinite(err), err, np.inf)
