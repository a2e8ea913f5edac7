"""Training of StereoDRNet (the PyTorch reference in stereodrnet.py); the command line is
``python3 weights-tools/train.py``.

Losses (paper Sec. 3.5, Eq. 4 and 9):
    L = sum_k w_k * Huber(d_k)  (w = 0.2, 0.4, 0.6; both channels of d_k: the left view
        against the left ground truth, the right view against the right ground truth)
      + 1.2 * Huber(D_ref)       (refined left disparity)
      + 0.3 * BCE(O, O_gt)       (occlusion logit against the left view's occlusion)
Huber = smooth L1 (beta 1) averaged over valid pixels (finite ground truth, 0 <= gt < maxdisp).
Optional, not in the paper (``--dist-loss W``): + W * sum_k w_k * CE(p_k, q), the cross-entropy
of each head's disparity distribution p_k (the softmax that the regression averages) against a
unimodal target q(d) = softmax_d(-|d - gt| / sigma) (``--dist-sigma``), as AcfNet (Zhang et al.,
AAAI 2020) adds to PSMNet: the regression loss alone only constrains the mean of p_k.
Adam (0.9, 0.999), random crops.

Data: the synthetic generator (synth.py, on the fly; default) or, through datasets.py,
SceneFlow / KITTI / Middlebury folders. ``--antialias-mix P`` draws a share P of the synthetic
scenes 2x2-supersampled (synth.generate's ``antialias=2``: boundary pixels mix the colours of
both sides, as in a camera's image, instead of the hard edges of a one-sample render); the
validation scenes stay hard-edged. ``--room-mix P --room-root DIR`` draws a share P of the
batches from rendered room videos instead (datasets.Rooms; scripts/render-rooms.sh renders
them); ``--room-val DIR`` validates on held-out ones beside the synthetic scenes.

Checkpoints (``--ckpt-dir DIR``): ``DIR/ckpt_latest.pt`` (model, optimizer, step, config,
RNG states, arguments) is written every ``--save-every-min`` minutes, at the end, and on
SIGTERM/SIGINT; a copy ``ckpt_stepNNNNNNN.pt`` is kept every ``--keep-every`` steps.
A run started with an existing ``DIR/ckpt_latest.pt`` resumes from it (the checkpoint's
model config wins over the command line). ``--init-weights W.safetensors`` starts a new
run from an exported weight file. Logs: stdout, ``DIR/train_log.csv`` (per logged step)
and ``DIR/val_log.csv`` (validation on fixed held-out synthetic scenes, seeds disjoint from
the training seeds).

Batch norm: at small batches the training-mode statistics are each crop's own, and a network
trained that way can come to depend on them: the default weights' run at batch 1 reached a
validation EPE (eval mode, fixed running statistics, as the exported file and the engine
normalise) about twice its training-mode EPE. ``--freeze-bn-at STEP`` averages the running
statistics once over ``--bn-recalib`` training batches at STEP and keeps them fixed from
then on (affine parameters still learn), so training normalises exactly as inference does;
``--freeze-bn-at 0`` freezes from the start of a (resumed) run.

Example (CPU, small config):
    python weights-tools/train.py --ckpt-dir RUN --feature-blocks 1 4 2 --maxdisp 96 \
        --crop 192 320 --batch 1 --threads 1
The same command runs on a GPU with ``--device cuda``. ``--amp`` trains under bfloat16
autocast, on CUDA and on CPUs with bfloat16 matrix units (Intel AMX: about 2.2x faster per
step measured on a 2-core Xeon); elsewhere time a few steps first, bfloat16 without
matrix units can be slower than float32. ``--channels-last`` keeps conv activations in
oneDNN's preferred layout (another 1.35x on that CPU with ``--amp``).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import signal
import time

import numpy as np
import torch
import torch.nn.functional as F

from . import synth
from .metrics import metrics
from .stereodrnet import StereoDRNet, StereoDRNetConfig, normalize
from .synth import TRAIN_SEED_BASE, VAL_SEED_BASE

LOSS_WEIGHTS = {"disp1": 0.2, "disp2": 0.4, "disp3": 0.6, "refined": 1.2, "occlusion": 0.3}


# ----------------------------------------------------------------------------- losses

def valid_mask(gt, maxdisp):
    return torch.isfinite(gt) & (gt >= 0) & (gt < maxdisp)


def masked_huber(pred, gt, mask):
    if not bool(mask.any()):
        return pred.sum() * 0.0
    return F.smooth_l1_loss(pred[mask], gt[mask], reduction="mean", beta=1.0)


def distribution_target(gt, maxdisp, sigma):
    """q(d) = softmax over d = 0..maxdisp-1 of -|d - gt| / sigma: (B, C, H, W) -> (B, C, D, H, W)."""
    d = torch.arange(maxdisp, dtype=torch.float32, device=gt.device).view(1, 1, -1, 1, 1)
    return torch.softmax(-(d - gt.float().unsqueeze(2)).abs() / sigma, dim=2)


def distribution_loss(cost, gt, mask, maxdisp, sigma, stride=1):
    """Mean over `mask` of the cross-entropy between the head's disparity distribution (softmax
    of the trilinearly upsampled -cost, as regress_disparity) and distribution_target(gt).
    stride > 1 evaluates it on a grid `stride` times coarser in y and x (the volume upsampled
    to H/stride x W/stride, the gt and mask taken at every stride-th pixel; half a pixel off
    the grid's sample points at stride 2): stride^2 times less work and memory."""
    if stride > 1:
        gt, mask = gt[..., ::stride, ::stride], mask[..., ::stride, ::stride]
    if not bool(mask.any()):
        return cost.sum() * 0.0
    up = F.interpolate(cost.float(), size=(maxdisp, *gt.shape[-2:]), mode="trilinear",
                       align_corners=False)
    ce = -(distribution_target(gt, maxdisp, sigma) * torch.log_softmax(-up, dim=2)).sum(2)
    return ce[mask].mean()


def compute_losses(out, batch, maxdisp, dist_weight=0.0, dist_sigma=1.5, dist_stride=1):
    """Returns (total, dict of float terms). `batch` tensors on the model's device. With
    dist_weight > 0, `out` needs the heads' cost volumes (model(..., return_intermediates=True))."""
    gl, gr = batch["disp_left"], batch["disp_right"]
    gt2 = torch.cat([gl, gr], 1)
    m2 = valid_mask(gt2, maxdisp)
    gt2 = torch.where(m2, gt2, torch.zeros_like(gt2))
    terms = {}
    total = 0.0
    for k in ("disp1", "disp2", "disp3"):
        if k in out:
            terms[k] = masked_huber(out[k].float(), gt2, m2)
            total = total + LOSS_WEIGHTS[k] * terms[k]
            if dist_weight > 0:
                c = "cost" + k[-1]
                terms["dist" + k[-1]] = distribution_loss(out[c], gt2, m2, maxdisp, dist_sigma, dist_stride)
                total = total + dist_weight * LOSS_WEIGHTS[k] * terms["dist" + k[-1]]
    if "disp_refined" in out:
        ml = m2[:, 0:1]
        terms["refined"] = masked_huber(out["disp_refined"].float(), gt2[:, 0:1], ml)
        total = total + LOSS_WEIGHTS["refined"] * terms["refined"]
    if "occlusion_logit" in out:
        ov = batch.get("occ_valid")
        ov = torch.ones_like(batch["occ_left"], dtype=torch.bool) if ov is None else ov > 0.5
        if bool(ov.any()):
            terms["occlusion"] = F.binary_cross_entropy_with_logits(
                out["occlusion_logit"].float()[ov], batch["occ_left"][ov])
        else:
            terms["occlusion"] = out["occlusion_logit"].sum() * 0.0
        total = total + LOSS_WEIGHTS["occlusion"] * terms["occlusion"]
    return total, {k: float(v.detach()) for k, v in terms.items()}


def optimizer_step(model, opt, loss, clip_grad=0.0):
    """Backpropagates `loss` and takes one step of `opt`, unless a gradient is not finite: then
    the gradients are dropped, the weights stay as they were and it returns False.

    Under bfloat16 autocast on some CPUs (seen on an AVX-512 AMD EPYC with PyTorch 2.15), the
    weight gradients of a Conv3d now and then come back NaN from finite inputs, at random, even
    on one thread; one such step would turn every weight it reaches into NaN for good. Skipping
    it, as mixed-precision training does for overflowed steps, keeps the run going."""
    opt.zero_grad(set_to_none=True)
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    if not all(bool(torch.isfinite(g).all()) for g in grads):
        opt.zero_grad(set_to_none=True)
        return False
    if clip_grad > 0:
        torch.nn.utils.clip_grad_norm_(model.parameters(), clip_grad)
    opt.step()
    return True


def final_left(out):
    return out["disp_refined"] if "disp_refined" in out else out["disp3"][:, 0:1]


def numpy_of(t):
    """A tensor (any device, dtype, autograd) as a float32 numpy array, for metrics()."""
    return t.detach().float().cpu().numpy()


def tensor_metrics(pred, gt, maxdisp=None, mask=None):
    """metrics.metrics() of torch tensors (the prediction, the gt and the optional bool mask)."""
    return metrics(numpy_of(pred), numpy_of(gt), None if mask is None else mask.cpu().numpy(), maxdisp)


# ----------------------------------------------------------------------------- data

def _collate(items):
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}


class SynthStream:
    """Deterministic stream of synthetic training batches: batch `step` uses the seeds
    TRAIN_SEED_BASE + step * batch + i."""

    def __init__(self, crop_hw, batch, maxdisp, scene_hw=None, antialias_mix=0.0, detail_mix=0.0):
        self.ds = synth.SyntheticStereo(2 ** 62, TRAIN_SEED_BASE, crop_hw, scene_hw, maxdisp,
                                        antialias_mix=antialias_mix, detail_mix=detail_mix)
        self.batch = batch

    def get(self, step):
        items = []
        for i in range(self.batch):
            it = self.ds.sample(TRAIN_SEED_BASE + step * self.batch + i)
            it["occ_valid"] = torch.ones_like(it["occ_left"])
            items.append(it)
        return _collate(items)


class DatasetStream:
    """Batches from a datasets.py dataset; epoch order from a permutation seeded by epoch."""

    def __init__(self, ds, batch, seed=0):
        self.ds, self.batch, self.seed = ds, batch, seed

    def get(self, step):
        n = len(self.ds)
        items = []
        for i in range(self.batch):
            j = step * self.batch + i
            epoch, pos = divmod(j, n)
            perm = np.random.default_rng([self.seed, epoch]).permutation(n)
            self.ds._epoch_rng = np.random.default_rng([self.seed, j])
            items.append(self.ds[int(perm[pos])])
        return _collate(items)


class MixedStream:
    """The synthetic stream with a share of its batches drawn from a second stream instead
    (``--room-mix``): batch `step` comes from `other` when a draw seeded by (seed, step) falls
    under `share`, so a resumed run sees the same batches."""

    def __init__(self, synth_stream, other, share, seed=0):
        self.synth, self.other, self.share, self.seed = synth_stream, other, share, seed

    def source(self, step):
        return "rooms" if np.random.default_rng([self.seed, step, 37]).random() < self.share else "synth"

    def get(self, step):
        return self.other.get(step) if self.source(step) == "rooms" else self.synth.get(step)


def make_stream(args, maxdisp):
    crop = tuple(args.crop)
    if args.data == "synth":
        stream = SynthStream(crop, args.batch, maxdisp, antialias_mix=args.antialias_mix, detail_mix=args.detail_mix)
        if args.room_mix > 0:
            from . import datasets

            if not args.room_root:
                raise SystemExit("--room-mix needs --room-root (scripts/render-rooms.sh renders one)")
            rooms = DatasetStream(datasets.Rooms(args.room_root, crop), args.batch, args.seed)
            stream = MixedStream(stream, rooms, args.room_mix, args.seed)
        return stream
    from . import datasets

    if not args.data_root:
        raise SystemExit(f"--data {args.data} needs --data-root")
    if args.data == "sceneflow":
        ds = datasets.SceneFlow(args.data_root, crop, split="TRAIN")
    elif args.data == "kitti":
        ds = datasets.KITTI(args.data_root, crop)
    elif args.data == "middlebury":
        ds = datasets.Middlebury(args.data_root, crop, scale=args.middlebury_scale)
    else:
        raise SystemExit(f"unknown --data {args.data}")
    return DatasetStream(ds, args.batch, args.seed)


def _validation_item(s, h=None, w=None):
    """A numpy sample (left, right, disp_left, occ_left), its top left h x w (all of it by
    default), as the batch of one that validate() reads."""
    def crop(a):
        return np.ascontiguousarray(a[:h, :w])

    return {
        "left": torch.from_numpy(crop(s["left"]).transpose(2, 0, 1).copy())[None],
        "right": torch.from_numpy(crop(s["right"]).transpose(2, 0, 1).copy())[None],
        "disp_left": torch.from_numpy(crop(s["disp_left"]))[None, None],
        "occ_left": torch.from_numpy(crop(s["occ_left"]))[None, None],
    }


def validation_set(count, hw, maxdisp):
    """Fixed held-out synthetic scenes (seeds VAL_SEED_BASE..)."""
    return [_validation_item(synth.generate(VAL_SEED_BASE + i, hw[0], hw[1], maxdisp)) for i in range(count)]


def room_validation_set(root, count, multiple=32):
    """Up to `count` frames of the held-out room videos under `root` (``--room-val``), spread
    evenly over them, each cropped at its top left to a multiple of `multiple` (the model's
    pad multiple)."""
    from . import datasets

    ds = datasets.Rooms(root)
    idx = np.unique(np.linspace(0, len(ds) - 1, min(count, len(ds))).round().astype(int))
    out = []
    for i in idx:
        s = ds.load(int(i))
        h, w = s["disp_left"].shape
        out.append(_validation_item(s, h // multiple * multiple, w // multiple * multiple))
    return out


@torch.no_grad()
def validate(model, vset, maxdisp, device):
    modes = [(m, m.training) for m in model.modules()]  # a frozen run's batch norms stay in eval
    model.eval()
    acc = {}
    for s in vset:
        out = model(normalize(s["left"].to(device)), normalize(s["right"].to(device)))
        gt = s["disp_left"].to(device)
        noc = ~s["occ_left"].to(device)
        for name, m in (("all", None), ("noc", noc)):
            r = tensor_metrics(final_left(out), gt, maxdisp, m)
            for k, v in r.items():
                acc.setdefault(f"{name}_{k}", []).append(v)
        if "disp3" in out:
            r = tensor_metrics(out["disp3"][:, 0:1], gt, maxdisp)
            acc.setdefault("d3_epe", []).append(r["epe"])
        if "occlusion" in out:
            occ = s["occ_left"].to(device)
            acc.setdefault("occ_acc", []).append(float(((out["occlusion"] > 0.5) == occ).float().mean() * 100))
    for m, training in modes:
        m.train(training)
    res = {}
    for k, v in acc.items():
        if k.endswith("_n"):
            continue
        res[k] = float(np.nanmean(v))
    return res


# ----------------------------------------------------------------------------- batch norm

def batchnorms(model):
    return [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]


def set_train_mode(model, bn_frozen):
    """model.train(), with every batch norm in eval mode when `bn_frozen`: it then normalises
    with its fixed running statistics (its affine weight and bias still learn), exactly as
    at inference."""
    model.train()
    if bn_frozen:
        for m in batchnorms(model):
            m.eval()


@torch.no_grad()
def recalibrate_bn(model, stream, first_step, count, device):
    """Replace every batch norm's running statistics by their plain average over `count`
    training batches (stream steps first_step..), computed in train mode without gradients.
    count 0 keeps the statistics the model has (e.g. a frozen run's, loaded by --init-weights)."""
    if count <= 0:
        return
    saved = [(m, m.momentum) for m in batchnorms(model)]
    for m, _ in saved:
        m.reset_running_stats()
        m.momentum = None  # cumulative moving average
    model.train()
    for i in range(count):
        b = stream.get(first_step + i)
        model(normalize(b["left"].to(device)), normalize(b["right"].to(device)))
    for m, mom in saved:
        m.momentum = mom


# ----------------------------------------------------------------------------- checkpoints

def _atomic_save(obj, path):
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def load_weights_file(model, path):
    """Load an exported .safetensors (f16 or f32) into the model; returns missing keys."""
    from safetensors.torch import load_file

    sd = load_file(path)
    own = model.state_dict()
    new = {}
    for k, v in sd.items():
        if k in own:
            new[k] = v.to(own[k].dtype) if own[k].is_floating_point() else v.to(own[k].dtype)
    missing = [k for k in own if k not in new and not k.endswith("num_batches_tracked")]
    unexpected = [k for k in sd if k not in own]
    model.load_state_dict(new, strict=False)
    return missing, unexpected


def weights_file_config(path):
    """The model config stored in a .safetensors file's metadata, if any."""
    try:
        from safetensors import safe_open

        with safe_open(path, framework="pt") as f:
            meta = f.metadata() or {}
    except Exception:
        return None
    for key in ("config", "stereodrnet_config", "model_config"):
        if key in meta:
            try:
                return json.loads(meta[key])
            except Exception:
                pass
    return None


def export_weights(ckpt_path, out_path, half):
    """Export a training checkpoint through export.py's export_state_dict (the training
    step and elapsed time go into the file's metadata)."""
    from .export import export_state_dict

    ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    cfg = StereoDRNetConfig.from_dict(ck["config"])
    meta = {"train_step": str(ck.get("step", "")), "train_elapsed_s": str(round(ck.get("elapsed_s", 0.0)))}
    export_state_dict(ck["model"], cfg, out_path, half=half, extra_metadata=meta)


def channels_last(model):
    """Stores the conv weights channels-last (NDHWC / NHWC), so that oneDNN's convolutions
    take and give activations in that layout instead of reordering them at every layer
    (measured 1.35x per step on CPU under --amp). The values, the state dict's names and
    shapes, and the exported file are unchanged."""
    for p in model.parameters():
        if p.dim() == 5:
            p.data = p.data.contiguous(memory_format=torch.channels_last_3d)
        elif p.dim() == 4:
            p.data = p.data.contiguous(memory_format=torch.channels_last)
    return model


# ----------------------------------------------------------------------------- main

def arg_parser():
    """train.py's options (the model card reads their defaults to write a run's command line)."""
    p = argparse.ArgumentParser(description="Train StereoDRNet", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--ckpt-dir", required=True, help="checkpoint/log folder (resumes from it)")
    p.add_argument("--data", default="synth", choices=["synth", "sceneflow", "kitti", "middlebury"])
    p.add_argument("--data-root", default=None)
    p.add_argument("--middlebury-scale", type=float, default=0.25)
    p.add_argument("--maxdisp", type=int, default=192)
    p.add_argument("--feature-blocks", type=int, nargs=3, default=[3, 15, 6])
    p.add_argument("--no-refinement", action="store_true")
    p.add_argument("--pooling", default="vortex", choices=["vortex", "pyramid"])
    p.add_argument("--crop", type=int, nargs=2, default=[256, 512], metavar=("H", "W"))
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--lr-milestones", type=int, nargs="*", default=[],
                   help="steps at which the learning rate is multiplied by --lr-gamma")
    p.add_argument("--lr-gamma", type=float, default=0.5)
    p.add_argument("--warmup", type=int, default=200, help="linear learning-rate warm-up steps")
    p.add_argument("--dist-loss", type=float, default=0.0, metavar="W",
                   help="weight of the distribution cross-entropy per head, times the head's weight (0 = off, the paper)")
    p.add_argument("--dist-sigma", type=float, default=1.5,
                   help="scale (px) of the Laplacian target of --dist-loss")
    p.add_argument("--dist-stride", type=int, default=2,
                   help="--dist-loss on every N-th pixel in y and x (1 = every pixel; 2 = 4x less work)")
    p.add_argument("--antialias-mix", type=float, default=0.0, metavar="P",
                   help="--data synth: share of scenes drawn with 2x2 supersampling (synth.generate's "
                        "antialias=2: mixed pixels at object boundaries, as a camera records them)")
    p.add_argument("--detail-mix", type=float, default=0.0, metavar="P",
                   help="--data synth: share of scenes drawn with twice the detail per pixel (synth.generate's "
                        "detail=2: the scene made at twice the size and box-filtered down, as photographs carry "
                        "more fine detail than scenes drawn at their own size)")
    p.add_argument("--room-mix", type=float, default=0.0, metavar="P",
                   help="--data synth: share of the batches drawn from the rendered rooms of --room-root "
                        "(datasets.Rooms) instead of the layered scenes")
    p.add_argument("--room-root", default=None,
                   help="folder of room videos as examples/synth_stereo writes them (scripts/render-rooms.sh)")
    p.add_argument("--room-val", default=None,
                   help="folder of held-out room videos (seeds the training rooms do not use): --val-count of "
                        "their frames are validated beside the synthetic scenes, as room_* columns of val_log.csv")
    p.add_argument("--clip-grad", type=float, default=0.0, help="max grad norm (0 = off)")
    p.add_argument("--steps", type=int, default=1_000_000, help="total steps (the run stops there)")
    p.add_argument("--max-minutes", type=float, default=0.0, help="stop after this long (0 = no limit)")
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--val-count", type=int, default=8)
    p.add_argument("--val-size", type=int, nargs=2, default=None, metavar=("H", "W"),
                   help="validation scene size (default: the crop size)")
    p.add_argument("--freeze-bn-at", type=int, default=-1,
                   help="from this step on, batch norms use fixed running statistics (recalibrated "
                        "once, over --bn-recalib batches) as at inference; -1 = never")
    p.add_argument("--bn-recalib", type=int, default=100,
                   help="training batches averaged into the running statistics when freezing "
                        "(0: keep the statistics the model has)")
    p.add_argument("--save-every-min", type=float, default=10.0)
    p.add_argument("--keep-every", type=int, default=2000)
    p.add_argument("--init-weights", default=None, help="start a new run from a .safetensors file")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch default)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--amp", action="store_true",
                   help="bfloat16 autocast: on CUDA, and on CPUs with bfloat16 matrix units "
                        "(AMX / AVX512-BF16), where it is about 2x faster; disparity regression "
                        "and losses stay in float32")
    p.add_argument("--channels-last", action="store_true",
                   help="channels-last conv weights and activations (faster on CPU, with --amp "
                        "above all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--export", default=None, help="export the final weights to this .safetensors")
    p.add_argument("--half", action="store_true", help="export as float16")
    return p


def parse_args(argv=None):
    return arg_parser().parse_args(argv)


def train(args):
    """Runs (or resumes) the training that `args` (parse_args()) describes; returns the last step."""
    if args.threads > 0:
        torch.set_num_threads(args.threads)
        cv_threads = 1
        try:
            import cv2

            cv2.setNumThreads(cv_threads)
        except Exception:
            pass
    os.makedirs(args.ckpt_dir, exist_ok=True)
    latest = os.path.join(args.ckpt_dir, "ckpt_latest.pt")
    device = torch.device(args.device)
    ckpt = None
    if os.path.exists(latest):
        ckpt = torch.load(latest, map_location="cpu", weights_only=False)
        cfg = StereoDRNetConfig.from_dict(ckpt["config"])
        print(f"resuming from {latest} at step {ckpt['step']}", flush=True)
    else:
        cfg_d = None
        if args.init_weights:
            cfg_d = weights_file_config(args.init_weights)
        if cfg_d is not None:
            cfg = StereoDRNetConfig.from_dict(cfg_d)
        else:
            cfg = StereoDRNetConfig(maxdisp=args.maxdisp, refinement=not args.no_refinement,
                                    feature_blocks=list(args.feature_blocks), pooling=args.pooling)
    torch.manual_seed(args.seed)
    model = StereoDRNet(cfg).to(device)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=args.lr, betas=(0.9, 0.999))
    step = 0
    bn_frozen = False
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        step = int(ckpt["step"])
        bn_frozen = bool(ckpt.get("bn_frozen", False))
        if "torch_rng" in ckpt:
            torch.set_rng_state(ckpt["torch_rng"])
        if "numpy_rng" in ckpt:
            np.random.set_state(ckpt["numpy_rng"])
    elif args.init_weights:
        missing, unexpected = load_weights_file(model, args.init_weights)
        print(f"initialised from {args.init_weights} (missing {len(missing)}, unexpected {len(unexpected)})",
              flush=True)
        if missing:
            print("  missing:", missing[:10], flush=True)
    if args.channels_last:
        channels_last(model)
    maxdisp = cfg.maxdisp
    nparams = sum(p.numel() for p in model.parameters())
    print(f"config {json.dumps(cfg.to_dict())}; {nparams / 1e6:.2f} M parameters; device {device}; "
          f"threads {torch.get_num_threads()}", flush=True)
    print(f"args {json.dumps(vars(args))}", flush=True)

    stream = make_stream(args, maxdisp)
    val_hw = tuple(args.val_size) if args.val_size else tuple(args.crop)
    m = cfg.pad_multiple
    val_hw = (max(m, val_hw[0] // m * m), max(m, val_hw[1] // m * m))
    vset = validation_set(args.val_count, val_hw, maxdisp) if args.val_count > 0 and args.val_every > 0 else []
    room_vset = room_validation_set(args.room_val, args.val_count, m) if args.room_val and args.val_every > 0 else []

    def lr_at(s):
        lr = args.lr * (args.lr_gamma ** sum(1 for ms in args.lr_milestones if s >= ms))
        if args.warmup > 0 and s < args.warmup:
            lr *= (s + 1) / args.warmup
        return lr

    stop = {"flag": False}

    def _handler(signum, frame):
        print(f"signal {signum}: saving and exiting after this step", flush=True)
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _handler)
    signal.signal(signal.SIGINT, _handler)

    def save(path=latest):
        _atomic_save({"model": model.state_dict(), "optimizer": opt.state_dict(), "step": step,
                      "config": cfg.to_dict(), "args": vars(args), "torch_rng": torch.get_rng_state(),
                      "numpy_rng": np.random.get_state(), "time": time.time(), "bn_frozen": bn_frozen,
                      "elapsed_s": elapsed0 + time.time() - t_start}, path)

    log_path = os.path.join(args.ckpt_dir, "train_log.csv")
    val_path = os.path.join(args.ckpt_dir, "val_log.csv")
    log_fields = ["step", "time", "elapsed_s", "lr", "loss", "disp1", "disp2", "disp3", "refined",
                  "occlusion", "dist1", "dist2", "dist3", "epe", "bad3", "step_s", "skipped", "rooms"]
    new_log = not os.path.exists(log_path)
    if not new_log:  # a resumed log keeps its columns
        with open(log_path, newline="") as f:
            log_fields = next(csv.reader(f), log_fields)
    logf = open(log_path, "a", newline="")
    logw = csv.DictWriter(logf, fieldnames=log_fields, extrasaction="ignore")
    if new_log:
        logw.writeheader()
    elapsed0 = float(ckpt.get("elapsed_s", 0.0)) if ckpt else 0.0
    t_start = time.time()
    last_save = time.time()
    acc, n_acc, t_acc = {}, 0, 0.0
    use_amp = args.amp and device.type in ("cuda", "cpu")
    set_train_mode(model, bn_frozen)

    while step < args.steps and not stop["flag"]:
        if args.max_minutes > 0 and (time.time() - t_start) > args.max_minutes * 60:
            print("time limit reached", flush=True)
            break
        if not bn_frozen and 0 <= args.freeze_bn_at <= step:
            tf = time.time()
            recalibrate_bn(model, stream, step, args.bn_recalib, device)
            bn_frozen = True
            set_train_mode(model, bn_frozen)
            print(f"step {step}: batch norms frozen, statistics averaged over {max(args.bn_recalib, 0)} batches "
                  f"({time.time() - tf:.0f}s)" + ("" if args.bn_recalib > 0 else ": kept as loaded"), flush=True)
        t0 = time.time()
        batch = {k: v.to(device, non_blocking=True) for k, v in stream.get(step).items()}
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=use_amp):
            out = model(normalize(batch["left"]), normalize(batch["right"]),
                        return_intermediates=args.dist_loss > 0)
        loss, terms = compute_losses(out, batch, maxdisp, args.dist_loss, args.dist_sigma,
                                     args.dist_stride)
        applied = optimizer_step(model, opt, loss, args.clip_grad)
        step += 1
        met = tensor_metrics(final_left(out), batch["disp_left"], maxdisp)
        dt = time.time() - t0
        terms["loss"] = float(loss.detach())
        terms["epe"], terms["bad3"] = met["epe"], met["bad3"]
        # the share of the logged steps whose update was skipped (a gradient not finite)
        terms["skipped"] = 0.0 if applied else 1.0
        if isinstance(stream, MixedStream):
            # the share of the logged steps drawn from the rooms
            terms["rooms"] = 1.0 if stream.source(step - 1) == "rooms" else 0.0
        for k, v in terms.items():
            acc[k] = acc.get(k, 0.0) + (v if math.isfinite(v) else 0.0)
        n_acc += 1
        t_acc += dt
        if step % args.log_every == 0 or step == 1:
            row = {k: v / n_acc for k, v in acc.items()}
            row.update(step=step, time=time.strftime("%Y-%m-%d %H:%M:%S"),
                       elapsed_s=round(elapsed0 + time.time() - t_start, 1), lr=lr_at(step - 1),
                       step_s=round(t_acc / n_acc, 3))
            logw.writerow({k: (round(v, 5) if isinstance(v, float) else v) for k, v in row.items()})
            logf.flush()
            print(f"step {step} loss {row['loss']:.4f} " + " ".join(
                f"{k} {row[k]:.3f}" for k in ("disp1", "disp2", "disp3", "refined", "occlusion", "dist1", "dist2", "dist3", "epe", "bad3")
                if k in row) + f" lr {row['lr']:.2e} {row['step_s']:.2f}s/step"
                  + (f" skipped {row['skipped']:.0%} (gradient not finite)" if row.get("skipped") else ""), flush=True)
            acc, n_acc, t_acc = {}, 0, 0.0
        if vset and step % args.val_every == 0:
            tv = time.time()
            res = validate(model, vset, maxdisp, device)
            if room_vset:
                res.update({f"room_{k}": v for k, v in validate(model, room_vset, maxdisp, device).items()})
            res = {"step": step, "time": time.strftime("%Y-%m-%d %H:%M:%S"), **{k: round(v, 4) for k, v in res.items()}}
            new_val = not os.path.exists(val_path)
            with open(val_path, "a", newline="") as vf:
                w = csv.DictWriter(vf, fieldnames=list(res.keys()))
                if new_val:
                    w.writeheader()
                w.writerow(res)
            print(f"val step {step}: " + " ".join(f"{k} {v}" for k, v in res.items() if k not in ("step", "time"))
                  + f" ({time.time() - tv:.0f}s)", flush=True)
        if args.keep_every > 0 and step % args.keep_every == 0:
            save(os.path.join(args.ckpt_dir, f"ckpt_step{step:07d}.pt"))
        if time.time() - last_save > args.save_every_min * 60:
            save()
            last_save = time.time()
            print(f"saved {latest} at step {step}", flush=True)
    save()
    logf.close()
    print(f"saved {latest} at step {step}", flush=True)
    if args.export:
        export_weights(latest, args.export, args.half)
        print(f"exported {args.export}", flush=True)
    return step

