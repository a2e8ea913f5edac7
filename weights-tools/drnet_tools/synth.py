"""FlyingThings-style synthetic stereo generator (numpy + OpenCV, vectorised).

A scene is a stack of layers defined in *left-view* coordinates on a canvas that is
``maxdisp`` pixels wider than the image (the right camera sees up to ``maxdisp`` pixels
further to the right of the left camera's frame):

* a background surface (slanted plane, sometimes gently curved, sometimes a "ground plane"
  whose disparity grows towards the bottom and saturates at a far wall);
* N objects: random polygons, ellipses (some with holes), thin bars, wires (thin
  polylines / curves) and large slanted / curved patches.

Every layer has its own disparity surface ``d(x, y) = a + b x + c y (+ e (x-cx)^2 + f (y-cy)^2)``
and its own texture (crops / rescales / colour jitter of photographs shipped with
scikit-image, multi-scale noise, stripes, checkers, flat colour on purpose, or mixes of those,
times a gentle shading gradient).

Both views are rendered with a z-buffer on disparity (nearer = larger disparity wins):

* left view: layer pixel ``x`` shows the texture at ``x`` and has disparity ``d(x, y)``;
* right view: right pixel ``xr`` of a layer shows the texture at the left coordinate ``xl``
  that solves ``xl = xr + d(xl, y)`` (fixed-point iteration from the planar solution),
  and has right disparity ``dR(xr) = xl - xr``.

Conventions (the project's): left pixel ``x`` matches right pixel ``x - dL(x)``; right pixel
``x`` matches left pixel ``x + dR(x)``.

Occlusion (the paper's definition, Sec. 4.1): a pixel is occluded when its left/right
disparities are inconsistent by more than 1 px,
``occ_left(x)  = |dL(x) - dR(round(x - dL(x)))| > 1``  or ``x - dL(x) < 0`` (out of frame);
``occ_right(x) = |dR(x) - dL(round(x + dR(x)))| > 1``  or ``x + dR(x) > W - 1``.
This coincides with true z-buffer visibility except on rare rounding pixels at borders
and where an occluder has almost the same disparity as the surface it hides
(tests/test_synth.py checks both).

``antialias=2`` (or more) draws the scene that many times finer and box-filters both views
down: pixels on object boundaries mix the colours of both sides, and wires thinner than a
pixel become partly transparent, as in a camera's image. Each pixel's disparity is that of
the layer covering most of its samples (the nearer one on a tie); occlusion then follows
from the same rule as above.

Photometric differences between the views (per-view gain per channel, gamma, bias, noise,
slight blur) can be switched off with ``photometric=False``.

Deterministic: the same ``seed`` (and arguments) gives the same arrays.

``python3 weights-tools/synth_preview.py --out DIR --count 8`` writes sample pairs as PNG for a look.
"""
from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

cv2.setNumThreads(1)

# Seed ranges: training samples use seeds >= TRAIN_SEED_BASE (one per sample, in order),
# validation uses VAL_SEED_BASE.., the model card's test set TEST_SEED_BASE.. (disjoint).
TRAIN_SEED_BASE = 10_000_000
VAL_SEED_BASE = 0
TEST_SEED_BASE = 1_000_000

# Photographs used for textures. The Middlebury "Motorcycle" pair is deliberately NOT used
# (it is the evaluation target).
_PHOTO_NAMES = [
    "astronaut", "coffee", "chelsea", "rocket", "camera", "coins", "moon", "page", "text",
    "brick", "grass", "gravel", "hubble_deep_field", "immunohistochemistry", "retina",
    "colorwheel", "clock", "logo",
]


@lru_cache(maxsize=1)
def _photos() -> tuple:
    """Load the scikit-image photographs once (float32 RGB in [0, 1])."""
    import skimage.data as skd

    out = []
    for name in _PHOTO_NAMES:
        try:
            img = getattr(skd, name)()
        except Exception:  # image not shipped in this scikit-image version
            continue
        img = np.asarray(img)
        if img.dtype == bool:
            img = img.astype(np.uint8) * 255
        img = img.astype(np.float32) / 255.0
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        elif img.shape[2] == 4:
            a = img[:, :, 3:4]
            img = img[:, :, :3] * a + (1.0 - a)
        if max(img.shape[:2]) > 900:  # keep the cache small
            s = 900.0 / max(img.shape[:2])
            img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        out.append(np.ascontiguousarray(img, dtype=np.float32))
    if not out:  # should not happen; keep the generator usable anyway
        rng = np.random.default_rng(0)
        out.append(rng.random((256, 256, 3), dtype=np.float32))
    return tuple(out)


# ----------------------------------------------------------------------------- textures

def _random_colour(rng) -> np.ndarray:
    return rng.random(3).astype(np.float32)


def _tex_photo(rng, h, w):
    photos = _photos()
    img = photos[rng.integers(len(photos))]
    ph, pw = img.shape[:2]
    scale = float(np.exp(rng.uniform(np.log(0.25), np.log(2.0))))
    scale = max(scale, (h + 2) / ph, (w + 2) / pw)
    img = cv2.resize(img, (max(int(math.ceil(pw * scale)), w + 1), max(int(math.ceil(ph * scale)), h + 1)),
                     interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    if rng.random() < 0.5:
        img = img[:, ::-1]
    if rng.random() < 0.3:
        img = img[::-1]
    if rng.random() < 0.3:
        img = np.ascontiguousarray(np.rot90(img, k=int(rng.integers(1, 4))))
        if img.shape[0] < h or img.shape[1] < w:
            img = cv2.resize(img, (max(w, img.shape[1]), max(h, img.shape[0])))
    y0 = int(rng.integers(0, img.shape[0] - h + 1))
    x0 = int(rng.integers(0, img.shape[1] - w + 1))
    t = np.array(img[y0:y0 + h, x0:x0 + w], dtype=np.float32)
    # colour jitter: channel mixing (hue/saturation-like), gain, bias
    mix = np.eye(3, dtype=np.float32) + rng.normal(0, 0.25, (3, 3)).astype(np.float32)
    if rng.random() < 0.2:  # desaturate
        mix = np.full((3, 3), 1 / 3, np.float32) * rng.uniform(0.8, 1.2, (1, 3)).astype(np.float32)
    t = t @ mix.T
    t = t * rng.uniform(0.6, 1.3) + rng.uniform(-0.15, 0.15)
    return t


def _tex_noise(rng, h, w):
    t = np.zeros((h, w, 3), np.float32)
    nscales = int(rng.integers(2, 5))
    scales = np.sort(rng.choice([1, 2, 4, 8, 16, 32, 64], size=nscales, replace=False))
    for s in scales:
        sh, sw = h // s + 2, w // s + 2
        small = rng.random((sh, sw, 3), dtype=np.float32)
        if rng.random() < 0.5:
            small[:] = small[:, :, :1]
        big = cv2.resize(small, (sw * s, sh * s), interpolation=cv2.INTER_CUBIC if s > 1 else cv2.INTER_NEAREST)
        t += big[:h, :w] * float(rng.uniform(0.3, 1.0)) * (s ** rng.uniform(0.0, 0.5))
    t -= t.min()
    t /= max(float(t.max()), 1e-6)
    c0, c1 = _random_colour(rng), _random_colour(rng)
    return c0 + (c1 - c0) * t


def _tex_stripes(rng, h, w):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    theta = rng.uniform(0, np.pi)
    period = float(np.exp(rng.uniform(np.log(3.0), np.log(40.0))))
    u = (xx * np.cos(theta) + yy * np.sin(theta)) / period
    kind = rng.integers(3)
    if kind == 0:  # sine stripes
        v = 0.5 + 0.5 * np.sin(2 * np.pi * u)
    elif kind == 1:  # hard stripes
        v = (np.floor(u * 2) % 2).astype(np.float32)
    else:  # checkers
        v2 = (xx * -np.sin(theta) + yy * np.cos(theta)) / period
        v = ((np.floor(u) + np.floor(v2)) % 2).astype(np.float32)
    c0, c1 = _random_colour(rng), _random_colour(rng)
    t = c0 + (c1 - c0) * v[:, :, None]
    return t.astype(np.float32)


def _tex_flat(rng, h, w):
    """Deliberately (nearly) textureless: flat colour, maybe a very gentle gradient."""
    c = _random_colour(rng)
    t = np.broadcast_to(c, (h, w, 3)).astype(np.float32)
    if rng.random() < 0.5:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        g = (xx * rng.normal(0, 0.3) / max(w, 1) + yy * rng.normal(0, 0.3) / max(h, 1))
        t = t + g[:, :, None]
    return t


def make_texture(rng, h, w, background=False) -> np.ndarray:
    r = rng.random()
    if background and 0.80 <= r < 0.90 and rng.random() < 0.7:
        r = rng.random() * 0.65  # large flat backgrounds: rarer (photo or noise instead)
    if r < 0.45:
        t = _tex_photo(rng, h, w)
    elif r < 0.65:
        t = _tex_noise(rng, h, w)
    elif r < 0.80:
        t = _tex_stripes(rng, h, w)
    elif r < 0.90:
        t = _tex_flat(rng, h, w)
    else:  # mixture
        a = _tex_photo(rng, h, w) if rng.random() < 0.5 else _tex_noise(rng, h, w)
        b = _tex_stripes(rng, h, w)
        alpha = float(rng.uniform(0.2, 0.8))
        t = a * (1 - alpha) + b * alpha
    # gentle shading (same in both views: Lambertian-like)
    if rng.random() < 0.6:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        sh = 1.0 + rng.normal(0, 0.25) * (xx / max(w, 1) - 0.5) + rng.normal(0, 0.25) * (yy / max(h, 1) - 0.5)
        t = t * sh[:, :, None]
    t = np.clip(t, 0.0, 1.0).astype(np.float32)
    # band-limit (a camera's optics): keeps resampling in the other view faithful
    t = cv2.GaussianBlur(t, (0, 0), sigmaX=0.7)
    return np.ascontiguousarray(t, dtype=np.float32)


# ----------------------------------------------------------------------------- shapes

def _shape_mask(rng, kind, h, w, H, W, ss=1):
    """Binary mask of a shape inside an (h, w) box (drawn ``ss`` times finer than the image)."""
    m = np.zeros((h, w), np.uint8)
    if kind == "ellipse":
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        cy, cx = (h - 1) / 2, (w - 1) / 2
        th = rng.uniform(0, np.pi)
        u = (xx - cx) * np.cos(th) + (yy - cy) * np.sin(th)
        v = -(xx - cx) * np.sin(th) + (yy - cy) * np.cos(th)
        r = max(h, w) / 2
        ax, ay = r * rng.uniform(0.4, 1.0), r * rng.uniform(0.2, 1.0)
        q = (u / ax) ** 2 + (v / ay) ** 2
        mm = q <= 1.0
        if rng.random() < 0.25:  # ring: a hole to see through
            mm &= q >= rng.uniform(0.15, 0.5)
        return mm
    if kind in ("polygon", "patch"):
        n = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.45, 1.0, n) if kind == "polygon" else rng.uniform(0.8, 1.0, n)
        pts = np.stack([(w - 1) / 2 * (1 + rad * np.cos(ang)), (h - 1) / 2 * (1 + rad * np.sin(ang))], 1)
        cv2.fillPoly(m, [np.round(pts * 4).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=2)
        return m.astype(bool)
    if kind == "bar":
        th = rng.uniform(0, np.pi)
        L = math.hypot(h, w) / 2
        t = rng.uniform(2.0, 10.0) / 2 * ss
        c, s = np.cos(th), np.sin(th)
        cx, cy = (w - 1) / 2, (h - 1) / 2
        pts = np.array([[cx - L * c - t * s, cy - L * s + t * c], [cx + L * c - t * s, cy + L * s + t * c],
                        [cx + L * c + t * s, cy + L * s - t * c], [cx - L * c + t * s, cy - L * s - t * c]])
        cv2.fillPoly(m, [np.round(pts * 4).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=2)
        return m.astype(bool)
    if kind == "wire":
        # a random cubic Bezier curve (or a few), 1-3 px thick
        for _ in range(int(rng.integers(1, 3))):
            P = rng.uniform([0, 0], [w - 1, h - 1], (4, 2))
            tt = np.linspace(0, 1, 64)[:, None]
            curve = ((1 - tt) ** 3 * P[0] + 3 * (1 - tt) ** 2 * tt * P[1] + 3 * (1 - tt) * tt ** 2 * P[2]
                     + tt ** 3 * P[3])
            cv2.polylines(m, [np.round(curve * 4).astype(np.int32)], False, 1,
                          thickness=int(rng.integers(1, 3 * ss + 1)), lineType=cv2.LINE_8, shift=2)
        return m.astype(bool)
    raise ValueError(kind)


# ----------------------------------------------------------------------------- layers

class _Layer:
    """A surface in left-view canvas coordinates: box, mask, texture, disparity function."""

    def __init__(self, x0, y0, mask, tex, a, b, c, e, f, cx, cy, dlo, dhi):
        self.x0, self.y0 = int(x0), int(y0)
        self.mask, self.tex = mask, tex
        self.h, self.w = mask.shape
        self.a, self.b, self.c, self.e, self.f, self.cx, self.cy = a, b, c, e, f, cx, cy
        self.dlo, self.dhi = dlo, dhi

    def disp(self, x, y):
        d = self.a + self.b * x + self.c * y
        if self.e or self.f:
            d = d + self.e * (x - self.cx) ** 2 + self.f * (y - self.cy) ** 2
        return np.clip(d, self.dlo, self.dhi)


def _sample_disparity(rng, maxdisp):
    """Disparity of a surface's centre: a mix that puts many samples near (large d) and
    many far (small d)."""
    r = rng.random()
    if r < 0.35:
        return rng.uniform(0, 1) ** 2.0 * maxdisp * 0.9  # far-heavy
    if r < 0.65:
        return (1 - rng.uniform(0, 1) ** 2.0) * maxdisp * 0.95  # near-heavy
    return rng.uniform(0.0, 0.95) * maxdisp


def _texture(rng, h, w, ss, background=False):
    """A texture for an (h, w) box of a scene drawn ss times finer than the image: made at
    image resolution and repeated ss x ss, so that box-filtering the render back down gives
    the same texture statistics as ss = 1 (boxes are aligned to multiples of ss)."""
    if ss == 1:
        return make_texture(rng, h, w, background)
    t = make_texture(rng, -(-h // ss), -(-w // ss), background)
    return np.ascontiguousarray(np.repeat(np.repeat(t, ss, 0), ss, 1)[:h, :w])


def _make_scene(rng, H, W, maxdisp, n_objects=None, ss=1):
    """Layers of a scene; H, W and maxdisp are those of the (ss times finer) canvas drawn."""
    Wc = W + int(math.ceil(maxdisp)) + 2  # canvas width in left coordinates
    dmax = float(maxdisp) - 1.0
    layers = []
    # background
    kind = rng.random()
    tex = _texture(rng, H, Wc, ss, background=True)
    mask = np.ones((H, Wc), bool)
    if kind < 0.3:  # ground plane + far wall
        far = rng.uniform(0, 0.25) * maxdisp
        horizon = rng.uniform(-0.2, 0.7) * H
        c = rng.uniform(0.1, 1.0) * (dmax - far) / max(H - horizon, 1)
        a, b = far - c * horizon, rng.normal(0, 0.03)
        bg = _Layer(0, 0, mask, tex, a, b, c, 0.0, 0.0, 0.0, 0.0, far, dmax)
    else:
        d0 = _sample_disparity(rng, maxdisp) * (0.5 if rng.random() < 0.7 else 1.0)
        b, c = rng.normal(0, 0.04), rng.normal(0, 0.06)
        e = rng.normal(0, 0.5) / max(W * W, 1) * maxdisp * 0.2 if rng.random() < 0.3 else 0.0
        f = rng.normal(0, 0.5) / max(H * H, 1) * maxdisp * 0.2 if rng.random() < 0.3 else 0.0
        a = d0 - b * W / 2 - c * H / 2
        bg = _Layer(0, 0, mask, tex, a, b, c, e, f, W / 2, H / 2, 0.0, dmax)
    layers.append(bg)

    if n_objects is None:
        n_objects = int(rng.integers(10, 32))
    diag = math.hypot(H, W)
    for _ in range(n_objects):
        r = rng.random()
        kind = ("polygon" if r < 0.35 else "ellipse" if r < 0.6 else "bar" if r < 0.75
                else "wire" if r < 0.87 else "patch")
        if kind == "patch":
            size = rng.uniform(0.3, 0.8) * diag
        elif kind in ("bar", "wire"):
            size = rng.uniform(0.1, 0.6) * diag
        else:
            size = float(np.exp(rng.uniform(np.log(0.05 * diag), np.log(0.5 * diag))))
        bh = max(4, int(size * rng.uniform(0.4, 1.0)))
        bw = max(4, int(size * rng.uniform(0.4, 1.0)))
        # mostly inside the left view; some only in the right camera's extra field of view
        cx = rng.uniform(-0.1 * W, W + 0.5 * (Wc - W))
        cy = rng.uniform(-0.1 * H, 1.1 * H)
        x0, y0 = int(cx - bw / 2) // ss * ss, int(cy - bh / 2) // ss * ss
        m = _shape_mask(rng, kind, bh, bw, H, W, ss)
        # clip the box to the canvas
        xa, ya = max(x0, 0), max(y0, 0)
        xb, yb = min(x0 + bw, Wc), min(y0 + bh, H)
        if xb - xa < 1 or yb - ya < 1:
            continue
        m = m[ya - y0:yb - y0, xa - x0:xb - x0]
        if not m.any():
            continue
        tex = _texture(rng, yb - ya, xb - xa, ss)
        d0 = _sample_disparity(rng, maxdisp)
        slope = 0.03 if rng.random() < 0.6 else 0.12
        if kind == "patch":
            slope *= 1.5
        b, c = rng.normal(0, slope), rng.normal(0, slope)
        b = float(np.clip(b, -0.4, 0.4))
        e = f = 0.0
        if kind in ("patch", "polygon", "ellipse") and rng.random() < 0.3:  # gently curved
            e = rng.normal(0, 1.0) * 0.25 * maxdisp / max(bw * bw, 1) * 0.5
            f = rng.normal(0, 1.0) * 0.25 * maxdisp / max(bh * bh, 1) * 0.5
        a = d0 - b * cx - c * cy
        layers.append(_Layer(xa, ya, m, tex, a, b, c, e, f, cx, cy, 0.0, dmax))
    return layers, Wc


def _sample_rows(tex, yy, xl):
    """Linear interpolation of tex (h, w, 3) along x at integer rows yy, float columns xl."""
    w = tex.shape[1]
    x0 = np.floor(xl).astype(np.int64)
    fr = (xl - x0).astype(np.float32)[..., None]
    x0c = np.clip(x0, 0, w - 1)
    x1c = np.clip(x0 + 1, 0, w - 1)
    return tex[yy, x0c] * (1 - fr) + tex[yy, x1c] * fr


def _render(layers, H, W, maxdisp):
    """Z-buffer render of both views. Returns images, disparities, object ids."""
    img_l = np.zeros((H, W, 3), np.float32)
    img_r = np.zeros((H, W, 3), np.float32)
    dl = np.full((H, W), -np.inf, np.float32)
    dr = np.full((H, W), -np.inf, np.float32)
    id_l = np.full((H, W), -1, np.int16)
    id_r = np.full((H, W), -1, np.int16)
    for k, L in enumerate(layers):
        # ---- left view: integer left coordinates inside the layer's box
        xa, xb = L.x0, min(L.x0 + L.w, W)
        if xb > xa:
            ys = np.arange(L.y0, L.y0 + L.h)
            xs = np.arange(xa, xb)
            Y, X = np.meshgrid(ys, xs, indexing="ij")
            m = L.mask[:, xa - L.x0:xb - L.x0]
            d = L.disp(X.astype(np.float32), Y.astype(np.float32)).astype(np.float32)
            win = m & (d > dl[L.y0:L.y0 + L.h, xa:xb])
            sub_d = dl[L.y0:L.y0 + L.h, xa:xb]
            sub_d[win] = d[win]
            img_l[L.y0:L.y0 + L.h, xa:xb][win] = L.tex[:, xa - L.x0:xb - L.x0][win]
            id_l[L.y0:L.y0 + L.h, xa:xb][win] = k
        # ---- right view: right columns that can see this layer
        xs_lo = int(math.floor(L.x0 - L.dhi)) - 1
        xs_hi = int(math.ceil(L.x0 + L.w - 1 - L.dlo)) + 1
        ra, rb = max(xs_lo, 0), min(xs_hi + 1, W)
        if rb <= ra:
            continue
        ys = np.arange(L.y0, L.y0 + L.h, dtype=np.float32)
        xr = np.arange(ra, rb, dtype=np.float32)
        Y, XR = np.meshgrid(ys, xr, indexing="ij")
        # solve xl = xr + d(xl, y): planar closed form, then fixed-point steps
        denom = 1.0 - L.b
        xl = (XR + L.a + L.c * Y) / denom
        for _ in range(4):
            xl = XR + L.disp(xl, Y)
        d = (xl - XR).astype(np.float32)
        lx = xl - L.x0  # layer-local float column
        li = np.rint(lx).astype(np.int64)
        inside = (li >= 0) & (li < L.w)
        liy = (Y - L.y0).astype(np.int64)
        m = np.zeros_like(inside)
        m[inside] = L.mask[liy[inside], li[inside]]
        sub_d = dr[L.y0:L.y0 + L.h, ra:rb]
        win = m & (d > sub_d)
        sub_d[win] = d[win]
        if win.any():
            img_r[L.y0:L.y0 + L.h, ra:rb][win] = _sample_rows(L.tex, liy[win], lx[win])
        id_r[L.y0:L.y0 + L.h, ra:rb][win] = k
    return img_l, img_r, dl, dr, id_l, id_r


def _box_down(img, disp, ids, ss):
    """One view drawn ss times finer -> image resolution (see ``generate``)."""
    Hs, Ws = disp.shape
    H, W = Hs // ss, Ws // ss
    img = img.reshape(H, ss, W, ss, 3).mean(axis=(1, 3), dtype=np.float32)
    d = disp.reshape(H, ss, W, ss).transpose(0, 2, 1, 3).reshape(H, W, ss * ss)
    i = ids.reshape(H, ss, W, ss).transpose(0, 2, 1, 3).reshape(H, W, ss * ss)
    same = i[..., :, None] == i[..., None, :]  # (H, W, n, n)
    count = same.sum(-1)
    # most samples first, then the nearest (largest disparity); d < 1e4 always
    pick = np.argmax(count * 1e4 + d, axis=-1)
    idk = np.take_along_axis(i, pick[..., None], -1)
    mine = i == idk
    d_out = (np.where(mine, d, 0).sum(-1) / mine.sum(-1) / ss).astype(np.float32)
    return np.ascontiguousarray(img), d_out, idk[..., 0]


def lr_occlusion(disp_left, disp_right, thresh=1.0):
    """Occlusion of both views by the left/right consistency rule (plus out-of-frame).

    occ_left(x)  = x - dL(x) < 0      or |dL(x) - dR(round(x - dL(x)))| > thresh
    occ_right(x) = x + dR(x) > W - 1  or |dR(x) - dL(round(x + dR(x)))| > thresh
    """
    H, W = disp_left.shape
    xs = np.arange(W, dtype=np.float32)[None, :]
    rows = np.arange(H)[:, None]
    xr = xs - disp_left
    xri = np.clip(np.rint(xr).astype(np.int64), 0, W - 1)
    occ_l = (xr < -0.5) | (np.abs(disp_left - disp_right[rows, xri]) > thresh)
    xl = xs + disp_right
    xli = np.clip(np.rint(xl).astype(np.int64), 0, W - 1)
    occ_r = (xl > W - 0.5) | (np.abs(disp_right - disp_left[rows, xli]) > thresh)
    return occ_l, occ_r


def _photometric(rng, img, strength=1.0):
    g = rng.uniform(1 - 0.2 * strength, 1 + 0.2 * strength, 3).astype(np.float32)
    gamma = float(np.exp(rng.uniform(-0.2, 0.2) * strength))
    bias = float(rng.uniform(-0.04, 0.04) * strength)
    out = np.clip(img, 0, 1) ** gamma * g + bias
    sig = rng.uniform(0, 0.8) * strength
    if sig > 0.3:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=sig)
    out = out + rng.normal(0, rng.uniform(0, 0.02) * strength, out.shape).astype(np.float32)
    return np.clip(out, 0, 1).astype(np.float32)


def generate(seed: int, H: int = 256, W: int = 512, maxdisp: float = 192, photometric: bool = True,
             n_objects: int | None = None, antialias: int = 1, detail: int = 1) -> dict:
    """One synthetic stereo pair.

    Returns a dict: left, right (H, W, 3) float32 in [0, 1]; disp_left, disp_right (H, W)
    float32 in [0, maxdisp - 1]; occ_left, occ_right (H, W) bool; id_left, id_right (H, W)
    int16 (index of the visible layer, 0 = background).

    ``antialias = s > 1`` draws the scene s times finer (s x s samples per pixel) and
    box-filters the views down, so object boundaries get the mixed pixels a camera records
    (thin wires become partly transparent); each pixel's disparity and id are those of the
    layer covering most of its samples (the nearer one on a tie), its disparity the mean over
    those samples. Textures keep the statistics of s = 1 (see ``_texture``).

    ``detail = k > 1`` makes the scene of an (k H, k W) canvas with disparities up to
    k maxdisp, its textures and shapes at that canvas's statistics, and box-filters it down
    by k: the same kind of scene seen k times smaller, with k times the texture detail per
    pixel (as photographs have more fine detail than scenes drawn at their own size).
    """
    ss, k = int(antialias), int(detail)
    if ss < 1 or k < 1:
        raise ValueError(f"antialias and detail must be >= 1, got {antialias}, {detail}")
    rng = np.random.default_rng(int(seed))
    f = ss * k
    layers, _ = _make_scene(rng, H * f, W * f, maxdisp * f, n_objects, ss)
    img_l, img_r, dl, dr, id_l, id_r = _render(layers, H * f, W * f, maxdisp * f)
    if f > 1:
        img_l, dl, id_l = _box_down(img_l, dl, id_l, f)
        img_r, dr, id_r = _box_down(img_r, dr, id_r, f)
        np.minimum(dl, maxdisp - 1.0, out=dl)
        np.minimum(dr, maxdisp - 1.0, out=dr)
    # the background covers the whole canvas, so every pixel is set
    occ_l, occ_r = lr_occlusion(dl, dr)
    if photometric:
        # a common exposure change then per-view differences
        common = float(rng.uniform(0.7, 1.3))
        img_l = _photometric(rng, img_l * common)
        img_r = _photometric(rng, img_r * common)
    return {
        "left": np.ascontiguousarray(img_l, np.float32),
        "right": np.ascontiguousarray(img_r, np.float32),
        "disp_left": dl, "disp_right": dr,
        "occ_left": occ_l, "occ_right": occ_r,
        "id_left": id_l, "id_right": id_r,
    }


def warp_right_to_left(right, disp_left):
    """Sample the right image at (y, x - dL) with linear interpolation along x."""
    H, W = disp_left.shape
    xs = np.arange(W, dtype=np.float32)[None, :] - disp_left
    rows = np.broadcast_to(np.arange(H)[:, None], (H, W))
    return _sample_rows(right, rows, np.clip(xs, 0, W - 1))


# ----------------------------------------------------------------------------- torch wrapper

class SyntheticStereo:
    """torch-style Dataset of random crops from generated scenes.

    Item ``i`` is generated from seed ``base_seed + i`` (scene size ``scene_hw``) and cropped
    at a seeded random position to ``crop_hw``; returns a dict of torch tensors:
    left, right (3, h, w) in [0, 1]; disp_left, disp_right (1, h, w); occ_left, occ_right
    (1, h, w) float 0/1. Right-view occlusion and disparity are computed on the full scene,
    so the crop does not create false occlusions.
    """

    def __init__(self, length, base_seed, crop_hw=(256, 512), scene_hw=None, maxdisp=192,
                 photometric=True, antialias_mix=0.0, detail_mix=0.0):
        self.length = int(length)
        self.base_seed = int(base_seed)
        self.crop_hw = tuple(crop_hw)
        if scene_hw is None:
            scene_hw = (crop_hw[0] + crop_hw[0] // 4, crop_hw[1] + crop_hw[1] // 4)
        self.scene_hw = tuple(scene_hw)
        self.maxdisp = maxdisp
        self.photometric = photometric
        for name, share in (("antialias_mix", antialias_mix), ("detail_mix", detail_mix)):
            if not 0.0 <= share <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {share}")
        self.antialias_mix = float(antialias_mix)
        self.detail_mix = float(detail_mix)

    @staticmethod
    def _drawn(seed, share, salt):
        """2 for a share `share` of the seeds (decided by the seed and `salt` alone), else 1."""
        if share <= 0.0:
            return 1
        return 2 if np.random.default_rng([int(seed), salt]).random() < share else 1

    def antialias(self, seed):
        """The supersampling of the scene with this seed: 2 for a share antialias_mix of the
        seeds (decided by the seed alone), else 1."""
        return self._drawn(seed, self.antialias_mix, 11)

    def detail(self, seed):
        """The detail factor of the scene with this seed (generate's ``detail``): 2 for a share
        detail_mix of the seeds (decided by the seed alone, independently of antialias), else 1."""
        return self._drawn(seed, self.detail_mix, 13)

    def __len__(self):
        return self.length

    def sample(self, seed):
        import torch

        H, W = self.scene_hw
        s = generate(seed, H, W, self.maxdisp, self.photometric, antialias=self.antialias(seed),
                     detail=self.detail(seed))
        ch, cw = self.crop_hw
        rng = np.random.default_rng([int(seed), 7])
        y0 = int(rng.integers(0, H - ch + 1))
        x0 = int(rng.integers(0, W - cw + 1))
        sl = (slice(y0, y0 + ch), slice(x0, x0 + cw))
        out = {}
        for k in ("left", "right"):
            out[k] = torch.from_numpy(np.ascontiguousarray(s[k][sl].transpose(2, 0, 1)))
        for k in ("disp_left", "disp_right", "occ_left", "occ_right"):
            out[k] = torch.from_numpy(np.ascontiguousarray(s[k][sl], dtype=np.float32))[None]
        return out

    def __getitem__(self, i):
        if i < 0 or i >= self.length:
            raise IndexError(i)
        return self.sample(self.base_seed + int(i))

