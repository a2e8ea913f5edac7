"""The engine's operations around the network, in Python (drnet_tools/engine_ops.py)."""
import numpy as np

from drnet_tools import engine_ops


def _median_by_definition(disp, img, radius):
    """engine_ops.weighted_median's definition as a plain loop (as reference::median in Rust)."""
    step, n, ss = engine_ops.median_grid(radius)
    h, w = disp.shape
    out = np.zeros_like(disp)
    for y in range(h):
        for x in range(w):
            s = []
            for j in range(-n, n + 1):
                for i in range(-n, n + 1):
                    qy, qx = y + step * j, x + step * i
                    if 0 <= qy < h and 0 <= qx < w:
                        e2 = float(((img[qy, qx] - img[y, x]) ** 2).sum())
                        wt = np.exp(-(e2 / (2 * 0.1 ** 2) + step * step * (i * i + j * j) / (2 * ss * ss)))
                        s.append((disp[qy, qx], wt))
            s.sort(key=lambda t: t[0])
            half, acc = sum(t[1] for t in s) / 2, 0.0
            for d, wt in s:
                acc += wt
                if acc >= half:
                    out[y, x] = d
                    break
    return out


def test_weighted_median_matches_its_definition_and_snaps_to_the_outline():
    rng = np.random.default_rng(5)
    h, w = 32, 40
    yy, xx = np.mgrid[0:h, 0:w]
    fg = (yy - 16) ** 2 + (xx - 18) ** 2 < 100
    img = np.where(fg[..., None], [0.8, 0.3, 0.2], [0.2, 0.5, 0.7]) + rng.normal(0, 0.02, (h, w, 3))
    img = img.clip(0, 1).astype(np.float32)
    spill = (yy - 16) ** 2 + (xx - 21) ** 2 < 100  # the disparity's disc 3 px right of the colour's
    disp = (np.where(spill, 30.0, 8.0) + rng.uniform(-2, 2, (h, w))).astype(np.float32)
    for radius in (1, 4, 7):
        got = engine_ops.weighted_median(disp, img, radius)
        want = _median_by_definition(disp, img, radius)
        assert np.mean(np.abs(got - want) > 1e-6) < 0.01, radius
    got = engine_ops.weighted_median(disp, img, 7)
    truth = np.where(fg, 30.0, 8.0)
    assert (np.abs(got - truth) > 5).sum() * 4 < (np.abs(disp - truth) > 5).sum()
    assert engine_ops.median_grid(10) == (2, 5, 7.0) and engine_ops.median_grid(13)[:2] == (3, 4)


def _subpixel_by_definition(disp, left, right):
    """engine_ops.subpixel_refine's definition as a plain loop (as reference::subpixel in Rust)."""
    g = np.asarray(engine_ops.GREY)
    L, R = left @ g, right @ g
    h, w = disp.shape
    r = engine_ops.SUBPIXEL_RADIUS
    out = disp.astype(np.float64).copy()

    def samples(qx, qy, d):
        xs = qx - d
        x0 = int(np.floor(xs))
        if x0 < 1 or x0 > w - 3:
            return None
        f = xs - x0
        lin = lambda a: R[qy, a] * (1 - f) + R[qy, a + 1] * f
        return [lin(x0 + 1), lin(x0), lin(x0 - 1)]  # o = -1, 0, +1

    for y in range(h):
        for x in range(w):
            d = float(disp[y, x])
            if samples(x, y, d) is None:
                continue
            ls, ss = [], []
            for qy in range(max(y - r, 0), min(y + r, h - 1) + 1):
                for qx in range(max(x - r, 0), min(x + r, w - 1) + 1):
                    s = samples(qx, qy, d)
                    if s is not None:
                        ls.append(L[qy, qx])
                        ss.append(s)
            ls, ss = np.array(ls), np.array(ss)
            vl = ls.var()
            c = [1 - np.mean((ls - ls.mean()) * (ss[:, o] - ss[:, o].mean())) / np.sqrt(max(vl * ss[:, o].var(), 1e-8))
                 for o in range(3)]
            den = c[0] - 2 * c[1] + c[2]
            if vl > engine_ops.SUBPIXEL_TEXTURE and den > engine_ops.SUBPIXEL_CURVATURE:
                out[y, x] = d + np.clip((c[0] - c[2]) / (2 * den), -1, 1)
    return out.astype(np.float32)


def _slanted_plane(seed, h, w):
    """A textured plane d = a + b x rendered exactly into both views (right(x_r) = T(x_l),
    x_r = x_l - d(x_l)), the top quarter one flat grey; returns left, right, truth."""
    rng = np.random.default_rng(seed)
    waves = [(rng.uniform(0.15, 1.2), rng.uniform(-0.3, 0.3), rng.uniform(0, 6.28), rng.uniform(0.02, 0.08)) for _ in range(18)]
    a, b = rng.uniform(6, 9), rng.uniform(0.02, 0.06)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    tex = lambda u, k: 0.5 + sum(amp * np.sin(fu * u + fy * yy + ph) for fu, fy, ph, amp in waves[6 * k:6 * k + 6])
    xl = (xx + a) / (1 - b)
    left = np.stack([tex(xx, k) for k in range(3)], -1).clip(0, 1)
    right = np.stack([tex(xl, k) for k in range(3)], -1).clip(0, 1)
    left[: h // 4], right[: h // 4] = 0.5, 0.5
    return left.astype(np.float32), right.astype(np.float32), (a + b * xx).astype(np.float32)


def test_subpixel_refine_matches_its_definition_and_sharpens():
    h, w = 24, 40
    left, right, truth = _slanted_plane(3, h, w)
    start = (truth + np.random.default_rng(4).uniform(-0.6, 0.6, (h, w))).astype(np.float32)
    got = engine_ops.subpixel_refine(start, left, right)
    want = _subpixel_by_definition(start, left, right)
    assert np.mean(np.abs(got - want) > 1e-5) < 0.01
    assert np.mean(np.abs(got - start) > 1e-4) > 0.5  # it did something
    r = engine_ops.SUBPIXEL_RADIUS
    flat, tex = slice(0, h // 4 - r), (slice(h // 4 + r, h - 2), slice(8, w - 8))
    assert np.array_equal(got[flat], start[flat])  # textureless: left alone
    before, after = np.abs(start - truth)[tex].mean(), np.abs(got - truth)[tex].mean()
    assert before > 0.2 and after < 0.4 * before, (before, after)


def test_resize_is_the_engines():
    """engine_ops.resize: the engine's triangle filter (tests/image.rs: resize_hand_computed)."""
    np.testing.assert_array_equal(engine_ops.resize(np.array([[0.0, 3.0]]), 1, 4), [[0.0, 0.75, 2.25, 3.0]])
    np.testing.assert_array_equal(engine_ops.resize(np.array([[0.0, 4.0, 8.0, 12.0]]), 1, 2), [[2.5, 9.5]])
    x = np.random.default_rng(3).random((7, 9, 3)).astype(np.float32)
    np.testing.assert_allclose(engine_ops.resize(x, 7, 9), x, atol=1e-7)
    # a ramp halved: each output sample is the mean position of its two source pixels
    # (symmetric taps 1/4, 3/4, 3/4, 1/4), away from the clamped ends; enlarged 1.5 times it
    # is interpolated linearly between the pixel centres
    ramp = np.tile(np.arange(20, dtype=np.float32), (6, 1))
    np.testing.assert_allclose(engine_ops.resize(ramp, 6, 10)[:, 1:-1], np.tile(np.arange(1, 9) * 2 + 0.5, (6, 1)), atol=1e-5)
    np.testing.assert_allclose(engine_ops.resize(ramp, 6, 30)[:, 1:-1], np.tile((np.arange(1, 29) + 0.5) / 1.5 - 0.5, (6, 1)), atol=1e-5)
    assert engine_ops.network_size(500, 741, 1.5) == (750, 1112) and engine_ops.network_size(5, 7, 1.0) == (5, 7)
    assert engine_ops.network_size(370, 427, 1.5) == (555, 641)  # 640.5 rounds up, as in the engine
