#!/usr/bin/env python3
"""Float32 error of Winograd F(m, 3) at a choice of interpolation points, on one 2D layer.

The engine's F(4, 3) points (src/ops/winograd_mats.rs) were picked with this script: it runs a
3x3 convolution of ReLU-like inputs (64 input channels, 1/sqrt(9 C) weights) through
V = BT d B, M = sum over channels of U V (U = G g GT from float64, rounded), Y = AT M A, all in
float32 with the rounding order of the engine's kernels, and prints the relative L2 error
against the float64 direct convolution, next to the float32 direct convolution's.

    python3 benches/winograd_points.py            # the named point sets
    python3 benches/winograd_points.py --search   # every symmetric dyadic pair for F(4, 3)
    python3 benches/winograd_points.py --block 16 # the GEMM summing 16 channels at a time

Needs numpy. Seeded: every run prints the same figures.
"""
import argparse
import itertools

import numpy as np

F = np.float32


def poly(roots):
    """Coefficients (lowest power first) of prod (x - r)."""
    c = [1.0]
    for r in roots:
        n = [0.0] * (len(c) + 1)
        for i, v in enumerate(c):
            n[i + 1] += v
            n[i] -= r * v
        c = n
    return c


def toom_cook(m, points):
    """BT, G, AT of F(m, 3) at m + 1 finite points and infinity (as winograd_mats.rs builds them)."""
    a = m + 2
    bt, g = [], []
    for j, p in enumerate(points):
        others = [q for l, q in enumerate(points) if l != j]
        bt.append((poly(others) + [0.0] * a)[:a])
        f = np.prod([p - q for q in others])
        g.append([1 / f, p / f, p * p / f])
    bt.append(poly(points))
    g.append([0.0, 0.0, 1.0])
    at = [[p**i for p in points] + [1.0 if i == m - 1 else 0.0] for i in range(m)]
    return np.array(bt), np.array(g), np.array(at)


def errors(m, points, c=64, k=32, tiles=300, seed=0, block=0):
    """(Winograd, direct) relative L2 errors of one layer in float32; `block` > 0: the GEMM
    sums `block` channels at a time into a fresh partial sum, then adds it to the total."""
    rng = np.random.default_rng(seed)
    bt, g, at = toom_cook(m, points)
    a = m + 2
    d = np.maximum(rng.standard_normal((tiles, c, a, a)), 0).astype(F)
    w = (rng.standard_normal((k, c, 3, 3)) / np.sqrt(9 * c)).astype(F)
    d64, w64 = d.astype(np.float64), w.astype(np.float64)
    exact = np.zeros((tiles, k, m, m))
    for i in range(m):
        for j in range(m):
            exact[:, :, i, j] = np.einsum("tcxy,kcxy->tk", d64[:, :, i:i + 3, j:j + 3], w64)
    u = np.einsum("ax,kcxy,by->kcab", g, w64, g).astype(F)
    t = np.einsum("ax,tcxy->tcay", bt.astype(F), d).astype(F)
    v = np.einsum("tcay,by->tcab", t, bt.astype(F)).astype(F)
    # the GEMM: one mat4x4 x vec4 (four channels) a step, added to the accumulator
    acc = np.zeros((tiles, k, a, a), F)
    part = np.zeros_like(acc)
    for c0 in range(0, c, 4):
        s = np.zeros_like(acc)
        for ch in range(c0, c0 + 4):
            s = (s + (u[None, :, ch] * v[:, ch][:, None]).astype(F)).astype(F)
        if block:
            part = (part + s).astype(F)
            if (c0 + 4) % block == 0:
                acc = (acc + part).astype(F)
                part[:] = 0
        else:
            acc = (acc + s).astype(F)
    acc = (acc + part).astype(F)
    t = np.einsum("ia,tkab->tkib", at.astype(F), acc).astype(F)
    y = np.einsum("tkib,jb->tkij", t, at.astype(F)).astype(F)
    direct = np.zeros((tiles, k, m, m), F)
    for ch in range(c):
        for x in range(3):
            for yy in range(3):
                direct = (direct + d[:, ch, x:x + m, yy:yy + m][:, None] * w[None, :, ch, x, yy, None, None]).astype(F)
    rel = lambda z: np.linalg.norm(z - exact) / np.linalg.norm(exact)
    return rel(y), rel(direct)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--search", action="store_true", help="every symmetric dyadic pair 0, +-a, +-b for F(4, 3)")
    ap.add_argument("--block", type=int, default=0, help="the GEMM sums this many channels into a fresh partial sum at a time (0: one running sum, as the engine)")
    args = ap.parse_args()
    if args.search:
        vals = [0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1, 1.25, 1.5, 1.75, 2, 2.5, 3]
        res = sorted((errors(4, [0, a, -a, b, -b], k=16, tiles=200, seed=1)[0], a, b) for a, b in itertools.combinations(vals, 2))
        for e, a, b in res[:12]:
            print(f"F(4,3) at 0, +-{a}, +-{b}: {e:.2e}")
        return
    sets = [
        ("F(2,3) at 0, 1, -1 (the engine's)", 2, [0, 1, -1]),
        ("F(4,3) at 0, 1, -1, 2, -2 (Lavin & Gray)", 4, [0, 1, -1, 2, -2]),
        ("F(4,3) at 0, 1, -1, 1/2, -1/2 (Barabasz et al.)", 4, [0, 1, -1, 0.5, -0.5]),
        ("F(4,3) at 0, 3/4, -3/4, 3/2, -3/2 (the engine's)", 4, [0, 0.75, -0.75, 1.5, -1.5]),
    ]
    for name, m, pts in sets:
        e, direct = errors(m, pts, block=args.block)
        print(f"{name:52s} Winograd {e:.2e}   direct {direct:.2e}")


if __name__ == "__main__":
    main()
