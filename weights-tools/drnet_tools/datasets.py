"""Readers for real stereo datasets, in the same sample format as synth.SyntheticStereo.

Every dataset item is a dict of torch tensors:
    left, right          (3, h, w) float32 RGB in [0, 1]
    disp_left            (1, h, w) float32, +inf where unknown
    disp_right           (1, h, w) float32, +inf where unknown (or everywhere when absent)
    occ_left, occ_right  (1, h, w) float32 0/1 (left/right consistency rule where both
                         disparities are known)
    occ_valid            (1, h, w) float32 1 where occ_left is meaningful

Layouts understood (point `root` at the folder named here):
* SceneFlow (FlyingThings3D / Driving / Monkaa): a folder that contains
  ``frames_cleanpass`` (or ``frames_finalpass``) and ``disparity``, with
  ``.../left/NNNN.png``, ``.../right/NNNN.png`` and ``disparity/.../left|right/NNNN.pfm``.
  ``split`` ("TRAIN"/"TEST") filters on the path component when present.
* KITTI 2015: ``training/image_2``, ``training/image_3``, ``training/disp_occ_0``
  (``*_10.png``); KITTI 2012: ``training/colored_0``, ``colored_1``, ``disp_occ``.
  Disparity = uint16 PNG / 256, 0 = invalid. No right disparity / occlusion ground truth.
* Middlebury 2014: scene folders with ``im0.png``, ``im1.png``, ``disp0GT.pfm``
  (or ``disp0.pfm``) and optionally ``disp1.pfm``; +inf = unknown. ``scale`` (e.g. 0.25
  for quarter resolution) resizes images and scales disparities.
"""
from __future__ import annotations

import glob
import os
import re

import cv2
import numpy as np

from . import REPO
from .synth import lr_occlusion


# ----------------------------------------------------------------------------- file formats

def read_pfm(path: str) -> np.ndarray:
    """Read a PFM file (grey 'Pf' or colour 'PF'); returns float32, top row first."""
    with open(path, "rb") as f:
        header = f.readline().decode("latin-1").strip()
        if header not in ("PF", "Pf"):
            raise ValueError(f"{path}: not a PFM file")
        dims = f.readline().decode("latin-1")
        while dims.startswith("#"):
            dims = f.readline().decode("latin-1")
        w, h = map(int, dims.split())
        scale = float(f.readline().decode("latin-1").strip())
        endian = "<" if scale < 0 else ">"
        ch = 3 if header == "PF" else 1
        data = np.frombuffer(f.read(w * h * ch * 4), dtype=endian + "f4")
    data = data.reshape(h, w, ch) if ch == 3 else data.reshape(h, w)
    return np.ascontiguousarray(np.flipud(data)).astype(np.float32)


def write_pfm(path: str, img: np.ndarray) -> None:
    """Write a float32 PFM (little-endian), top row first in `img`."""
    img = np.asarray(img, dtype=np.float32)
    ch = 3 if img.ndim == 3 else 1
    with open(path, "wb") as f:
        f.write(("PF\n" if ch == 3 else "Pf\n").encode())
        f.write(f"{img.shape[1]} {img.shape[0]}\n".encode())
        f.write(b"-1\n")
        f.write(np.ascontiguousarray(np.flipud(img)).astype("<f4").tobytes())


def read_kitti_disp(path: str) -> np.ndarray:
    """KITTI disparity PNG (uint16 / 256); 0 = invalid -> +inf."""
    raw = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise FileNotFoundError(path)
    d = raw.astype(np.float32) / 256.0
    d[raw == 0] = np.inf
    return d


def write_kitti_disp(path: str, disp: np.ndarray) -> None:
    d = np.asarray(disp, dtype=np.float64)
    out = np.where(np.isfinite(d) & (d > 0), np.clip(np.round(d * 256.0), 1, 65535), 0).astype(np.uint16)
    cv2.imwrite(path, out)


def read_image(path: str) -> np.ndarray:
    """RGB float32 in [0, 1] (8- or 16-bit files)."""
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(path)
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    elif img.shape[2] == 4:
        img = img[:, :, :3]
    return (img[:, :, ::-1].astype(np.float32) / scale).copy()


def read_middlebury_disp(path: str) -> np.ndarray:
    d = read_pfm(path)
    d = d.astype(np.float32)
    d[~np.isfinite(d)] = np.inf
    return d


def resize_pair_disp(img, disp, scale):
    """Resize an image (area/linear) and a disparity (nearest, values times scale)."""
    if scale == 1.0:
        return img, disp
    h, w = img.shape[:2]
    nw, nh = int(round(w * scale)), int(round(h * scale))
    img = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    if disp is not None:
        disp = cv2.resize(disp, (nw, nh), interpolation=cv2.INTER_NEAREST) * scale
    return img, disp


def motorcycle():
    """Middlebury 2014 'Motorcycle' as shipped by scikit-image (quarter-ish resolution).

    Returns left, right (H, W, 3) float32 in [0, 1] and the left disparity (+inf = unknown)."""
    import skimage.data as skd

    left, right, disp = skd.stereo_motorcycle()
    disp = np.asarray(disp, dtype=np.float32).copy()
    disp[~np.isfinite(disp)] = np.inf
    return (left.astype(np.float32) / 255.0, right.astype(np.float32) / 255.0, disp)


ALOE_DIR = os.path.join(REPO, "samples", "aloe")


def aloe(k=3):
    """Middlebury 2006 'Aloe' (Scharstein & Pal, CVPR 2007; Hirschmueller & Scharstein,
    CVPR 2007) as OpenCV's sample data ships it and the repository bundles it
    (``samples/aloe``: aloeL.jpg, aloeR.jpg, 1282 x 1110 JPEG; aloeGT.png, the left
    disparity in px at that size, 0 = unknown), reduced by ``k`` (3: Middlebury's
    third size, 427 x 370, GT 14.3-70.3 px): images averaged over k x k blocks (the last
    columns / rows that do not fill a block dropped), the GT taken at each block's centre
    pixel ((k - 1) // 2 within it; the exact centre for odd k) and divided by k.

    Returns left, right (H, W, 3) float32 in [0, 1] and the left disparity (+inf = unknown)."""
    def load(name):
        img = cv2.imread(os.path.join(ALOE_DIR, name), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise FileNotFoundError(f"{os.path.join(ALOE_DIR, name)}: not found (samples/aloe in the repository)")
        return img

    def blocks(img):
        h, w = img.shape[0] // k * k, img.shape[1] // k * k
        x = img[:h, :w].astype(np.float64).reshape(h // k, k, w // k, k, -1).mean((1, 3))
        return x.astype(np.float32)

    left = blocks(load("aloeL.jpg")[:, :, ::-1] / 255.0)
    right = blocks(load("aloeR.jpg")[:, :, ::-1] / 255.0)
    gt = load("aloeGT.png").astype(np.float32)
    c = (k - 1) // 2
    disp = gt[c::k, c::k][: left.shape[0], : left.shape[1]] / k
    disp[disp == 0] = np.inf
    return left, right, np.ascontiguousarray(disp)


# ----------------------------------------------------------------------------- samples

def make_sample(left, right, disp_left, disp_right=None):
    """numpy arrays -> sample dict of numpy arrays (see module doc), full size."""
    H, W = disp_left.shape
    dl = np.asarray(disp_left, np.float32)
    if disp_right is not None:
        dr = np.asarray(disp_right, np.float32)
        dl0 = np.where(np.isfinite(dl), dl, 0).astype(np.float32)
        dr0 = np.where(np.isfinite(dr), dr, 0).astype(np.float32)
        occ_l, occ_r = lr_occlusion(dl0, dr0)
        # occlusion is known where the left disparity and its match in the right are known
        xs = np.clip(np.rint(np.arange(W)[None, :] - dl0).astype(int), 0, W - 1)
        occ_valid = np.isfinite(dl) & np.isfinite(dr[np.arange(H)[:, None], xs])
    else:
        dr = np.full((H, W), np.inf, np.float32)
        occ_l = np.zeros((H, W), bool)
        occ_r = np.zeros((H, W), bool)
        occ_valid = np.zeros((H, W), bool)
    return {"left": left, "right": right, "disp_left": dl, "disp_right": dr,
            "occ_left": occ_l, "occ_right": occ_r, "occ_valid": occ_valid}


def to_torch(sample, crop_hw=None, rng=None):
    """Random crop (when crop_hw) and conversion to the tensor layout of the module doc."""
    import torch

    H, W = sample["disp_left"].shape
    if crop_hw is not None:
        ch, cw = crop_hw
        if H < ch or W < cw:  # pad bottom/right with edge replicate, unknown disparity
            ph, pw = max(0, ch - H), max(0, cw - W)
            padded = {}
            for k, v in sample.items():
                if v.ndim == 3:
                    padded[k] = np.pad(v, ((0, ph), (0, pw), (0, 0)), mode="edge")
                elif k.startswith("disp"):
                    padded[k] = np.pad(v, ((0, ph), (0, pw)), constant_values=np.inf)
                else:
                    padded[k] = np.pad(v, ((0, ph), (0, pw)), constant_values=False)
            sample, H, W = padded, H + ph, W + pw
        rng = rng or np.random.default_rng()
        y0 = int(rng.integers(0, H - ch + 1))
        x0 = int(rng.integers(0, W - cw + 1))
        sample = {k: v[y0:y0 + ch, x0:x0 + cw] for k, v in sample.items()}
    out = {}
    for k, v in sample.items():
        if v.ndim == 3:
            out[k] = torch.from_numpy(np.ascontiguousarray(v.transpose(2, 0, 1), dtype=np.float32))
        else:
            out[k] = torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32))[None]
    return out


class _PairDataset:
    """Common base: a list of (left, right, disp_left, disp_right or None) paths."""

    def __init__(self, items, crop_hw=None, seed=0, scale=1.0):
        if not items:
            raise FileNotFoundError(f"{type(self).__name__}: no stereo pairs found")
        self.items = items
        self.crop_hw = crop_hw
        self.seed = seed
        self.scale = scale
        self._epoch_rng = np.random.default_rng(seed)

    def __len__(self):
        return len(self.items)

    def load(self, i):
        raise NotImplementedError

    def __getitem__(self, i):
        s = self.load(i)
        return to_torch(s, self.crop_hw, self._epoch_rng)


class SceneFlow(_PairDataset):
    def __init__(self, root, crop_hw=None, split=None, passes=("frames_cleanpass", "frames_finalpass"), seed=0):
        items = []
        for p in passes:
            for lp in sorted(glob.glob(os.path.join(root, "**", p, "**", "left", "*.png"), recursive=True)
                             + sorted(glob.glob(os.path.join(root, p, "**", "left", "*.png"), recursive=True))):
                if split and f"{os.sep}{split}{os.sep}" not in lp:
                    continue
                rp = lp.replace(f"{os.sep}left{os.sep}", f"{os.sep}right{os.sep}")
                dlp = lp.replace(p, "disparity").replace(".png", ".pfm")
                drp = rp.replace(p, "disparity").replace(".png", ".pfm")
                if os.path.exists(rp) and os.path.exists(dlp):
                    items.append((lp, rp, dlp, drp if os.path.exists(drp) else None))
        items = sorted(set(items))
        super().__init__(items, crop_hw, seed)

    def load(self, i):
        lp, rp, dlp, drp = self.items[i]
        dl = np.abs(read_pfm(dlp))
        dr = np.abs(read_pfm(drp)) if drp else None
        return make_sample(read_image(lp), read_image(rp), dl, dr)


class KITTI(_PairDataset):
    def __init__(self, root, crop_hw=None, seed=0):
        items = []
        base = os.path.join(root, "training") if os.path.isdir(os.path.join(root, "training")) else root
        for l_dir, r_dir, d_dir in (("image_2", "image_3", "disp_occ_0"), ("colored_0", "colored_1", "disp_occ")):
            for dp in sorted(glob.glob(os.path.join(base, d_dir, "*_10.png"))):
                name = os.path.basename(dp)
                lp, rp = os.path.join(base, l_dir, name), os.path.join(base, r_dir, name)
                if os.path.exists(lp) and os.path.exists(rp):
                    items.append((lp, rp, dp, None))
        super().__init__(items, crop_hw, seed)

    def load(self, i):
        lp, rp, dp, _ = self.items[i]
        return make_sample(read_image(lp), read_image(rp), read_kitti_disp(dp))


class Middlebury(_PairDataset):
    def __init__(self, root, crop_hw=None, scale=1.0, seed=0):
        items = []
        for d in sorted(glob.glob(os.path.join(root, "**", "im0.png"), recursive=True)):
            scene = os.path.dirname(d)
            dl = next((os.path.join(scene, n) for n in ("disp0GT.pfm", "disp0.pfm")
                       if os.path.exists(os.path.join(scene, n))), None)
            if dl is None or not os.path.exists(os.path.join(scene, "im1.png")):
                continue
            dr = os.path.join(scene, "disp1.pfm")
            items.append((d, os.path.join(scene, "im1.png"), dl, dr if os.path.exists(dr) else None))
        super().__init__(items, crop_hw, seed, scale)

    def load(self, i):
        lp, rp, dlp, drp = self.items[i]
        l, dl = resize_pair_disp(read_image(lp), read_middlebury_disp(dlp), self.scale)
        r, dr = resize_pair_disp(read_image(rp), read_middlebury_disp(drp) if drp else None, self.scale)
        return make_sample(l, r, dl, dr)


class Rooms(_PairDataset):
    """Stereo videos of synthetic rooms as ``examples/synth_stereo`` writes them (``scripts/
    render-rooms.sh`` renders a training set): every frame of every folder under ``root`` that
    holds ``left/``, ``right/`` and ``gt/disparity/`` (PFM, left view), with ``gt/occlusion/``
    (PNG, 255 where the left pixel is hidden in the right view) as the occlusion target. The
    right view's disparity is not written, so its loss terms see no valid pixel."""

    def __init__(self, root, crop_hw=None, seed=0):
        items = []
        for lp in sorted(glob.glob(os.path.join(root, "**", "left", "*.png"), recursive=True)):
            seq = os.path.dirname(os.path.dirname(lp))
            name = os.path.splitext(os.path.basename(lp))[0]
            rp = os.path.join(seq, "right", name + ".png")
            dp = os.path.join(seq, "gt", "disparity", name + ".pfm")
            op = os.path.join(seq, "gt", "occlusion", name + ".png")
            if os.path.exists(rp) and os.path.exists(dp):
                items.append((lp, rp, dp, op if os.path.exists(op) else None))
        super().__init__(items, crop_hw, seed)

    def load(self, i):
        lp, rp, dp, op = self.items[i]
        dl = read_pfm(dp)
        s = make_sample(read_image(lp), read_image(rp), dl)
        if op is not None:
            occ = read_image(op)
            occ = occ[..., 0] if occ.ndim == 3 else occ
            s["occ_left"] = occ > 0.5
            s["occ_valid"] = np.isfinite(dl)
        return s


def calib_ndisp(scene_dir: str):
    """Middlebury calib.txt 'ndisp' value, or None."""
    p = os.path.join(scene_dir, "calib.txt")
    if not os.path.exists(p):
        return None
    m = re.search(r"ndisp\s*=\s*(\d+)", open(p).read())
    return int(m.group(1)) if m else None
