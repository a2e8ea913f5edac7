"""How well the network's confidence and its left-right check pick out its bad pixels: the
sparsification curves (bad-3 and EPE of the pixels kept, the most trusted first, against the share
kept), beside the oracle's (pixels sorted by their true error: the best any ranking can do) and
OpenCV SGBM's left-right check (its valid pixels: one point), on the real pairs Motorcycle and Aloe
and on the stereo videos of scripts/experiment.sh. The network's outputs come from the engine's own
command line (`drnet-wgpu infer --outputs pfm,conf,right`), so the figure is what users get.

    python3 weights-tools/sparsification.py --engine target/release/drnet-wgpu \\
        --experiment out/exp-101 --out docs/sparsification.png --json out/sparsification.json

Writes the figure (one panel a set) and the curves with their areas (AUC of bad-3 over the share
kept; lower is better) as JSON.
"""
import argparse
import json
import os
import subprocess
import tempfile

import numpy as np
from PIL import Image

from drnet_tools.datasets import aloe, motorcycle, read_pfm
from drnet_tools.engine_ops import lr_discrepancy
from drnet_tools.evaluation import REAL_PAIRS, sgbm

FRACTIONS = np.linspace(0.05, 1.0, 20)


def curve(err, score, fractions=FRACTIONS):
    """(bad-3 %, EPE) of the pixels kept, sorted by ascending score, at each share kept."""
    order = np.argsort(score, kind="stable")
    e = err[order]
    out = []
    for f in fractions:
        k = max(1, int(round(f * len(e))))
        out.append((100.0 * float(np.mean(e[:k] > 3.0)), float(np.mean(e[:k]))))
    return out


def auc(c, fractions=FRACTIONS):
    return float(np.trapezoid([b for b, _ in c], fractions) / (fractions[-1] - fractions[0]))


def engine_outputs(engine, left01, right01, tmp, name):
    """The engine's disparity, confidence and right view on one pair (scale 1), from its CLI."""
    paths = []
    for side, img in (("l", left01), ("r", right01)):
        p = os.path.join(tmp, f"{name}_{side}.png")
        Image.fromarray((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)).save(p)
        paths.append(p)
    out = os.path.join(tmp, name)
    subprocess.run([engine, "infer", *paths, "--out", out, "--outputs", "pfm,conf,right", "--scale", "1"],
                   check=True, stdout=subprocess.DEVNULL)
    stem = f"{name}_l"
    disp = read_pfm(os.path.join(out, f"{stem}_disp.pfm"))
    conf = np.asarray(Image.open(os.path.join(out, f"{stem}_conf.png")), dtype=np.float32) / 255.0
    right = read_pfm(os.path.join(out, f"{stem}_disp_right.pfm"))
    return disp, conf, right


class Pooled:
    """Pixels of a set (several pairs or frames) pooled: errors and the rankings' scores."""

    def __init__(self, name):
        self.name = name
        self.err, self.conf, self.lr = [], [], []
        self.sgbm_valid, self.sgbm_err = [], []

    def add(self, disp, conf, right, gt, sgbm_disp=None, sgbm_valid=None):
        m = np.isfinite(gt) & (gt > 0)
        self.err.append(np.abs(np.where(np.isfinite(disp), disp, 0) - gt)[m])
        self.conf.append(conf[m])
        self.lr.append(lr_discrepancy(disp, right)[m])
        if sgbm_disp is not None:
            self.sgbm_valid.append(sgbm_valid[m])
            self.sgbm_err.append(np.abs(sgbm_disp - gt)[m])

    def result(self):
        err, conf, lr = (np.concatenate(v) for v in (self.err, self.conf, self.lr))
        curves = {
            "confidence": curve(err, -conf),
            "left-right check": curve(err, lr),
            "oracle": curve(err, err),
        }
        r = {"pixels": int(len(err)), "fractions": FRACTIONS.tolist(), "curves": curves,
             "auc_bad3": {k: auc(c) for k, c in curves.items()}}
        if self.sgbm_valid:
            v, e = np.concatenate(self.sgbm_valid), np.concatenate(self.sgbm_err)
            r["sgbm_lr_check"] = {"kept": float(v.mean()), "bad3": 100.0 * float(np.mean(e[v] > 3.0)), "epe": float(e[v].mean())}
            # the network's pixels at SGBM's share, by confidence, for the comparison in the docs
            k = int(round(v.mean() * len(err)))
            r["network_at_sgbm_share"] = {"bad3": 100.0 * float(np.mean(err[np.argsort(-conf)[:k]] > 3.0))}
        return r


def experiment_set(folder, name):
    """The network's cached outputs of a reconstruction experiment (OUT/network), its sequence's
    ground truth (OUT/seq/gt/disparity) and SGBM (OUT/seq/sgbm)."""
    p = Pooled(name)
    net = os.path.join(folder, "network")
    seq = os.path.join(folder, "seq")
    stems = sorted(n[: -len("-refined.pfm")] for n in os.listdir(net) if n.endswith("-refined.pfm"))
    for s in stems:
        gt = read_pfm(os.path.join(seq, "gt", "disparity", f"{s}.pfm"))
        occ = np.asarray(Image.open(os.path.join(seq, "gt", "occlusion", f"{s}.png")).convert("L")) > 127
        gt = np.where(occ, np.inf, gt)
        sg = read_pfm(os.path.join(seq, "sgbm", f"{s}.pfm"))
        p.add(read_pfm(os.path.join(net, f"{s}-refined.pfm")), read_pfm(os.path.join(net, f"{s}-confidence.pfm")),
              read_pfm(os.path.join(net, f"{s}-d3-right.pfm")), gt, np.where(np.isfinite(sg), sg, 0), np.isfinite(sg))
    return p


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.6), squeeze=False)
    styles = {"confidence": ("C0", "-"), "left-right check": ("C1", "-"), "oracle": ("0.4", ":")}
    for ax, (name, r) in zip(axes[0], results.items()):
        f = r["fractions"]
        for k, c in r["curves"].items():
            col, ls = styles[k]
            ax.plot(f, [b for b, _ in c], ls, color=col, label=f"{k} (AUC {r['auc_bad3'][k]:.1f})")
        if "sgbm_lr_check" in r:
            s = r["sgbm_lr_check"]
            ax.plot([s["kept"]], [s["bad3"]], "s", color="C3", label=f"SGBM, its left-right check")
        ax.set_title(f"{name} ({r['pixels']:,} px)")
        ax.set_xlabel("share of pixels kept (most trusted first)")
        ax.set_ylabel("bad-3 of the kept pixels (%)")
        ax.set_xlim(0, 1)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--engine", default="target/release/drnet-wgpu")
    ap.add_argument("--experiment", action="append", default=[], help="a scripts/experiment.sh output folder (repeatable)")
    ap.add_argument("--no-real", action="store_true", help="leave out Motorcycle and Aloe")
    ap.add_argument("--out", default="docs/sparsification.png")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        if not a.no_real:
            for name, load in (("Motorcycle", motorcycle), ("Aloe", aloe)):
                left, right, gt = load()
                disp, conf, rview = engine_outputs(a.engine, left, right, tmp, name.lower())
                sd, sv = sgbm(left, right, REAL_PAIRS[name.lower()])
                p = Pooled(name)
                p.add(disp, conf, rview, gt, sd, sv)
                results[name] = p.result()
    if a.experiment:
        p = None
        for folder in a.experiment:
            q = experiment_set(folder, "")
            if p is None:
                p = q
            else:
                for attr in ("err", "conf", "lr", "sgbm_valid", "sgbm_err"):
                    getattr(p, attr).extend(getattr(q, attr))
        n = len(a.experiment)
        p.name = f"synthetic room{'s' if n > 1 else ''} ({n} video{'s' if n > 1 else ''})"
        results[p.name] = p.result()
    for name, r in results.items():
        s = r.get("sgbm_lr_check")
        line = ", ".join(f"{k} {v:.2f}" for k, v in r["auc_bad3"].items())
        extra = f"; SGBM keeps {100 * s['kept']:.1f} % at bad-3 {s['bad3']:.1f} %, the network at that share by confidence {r['network_at_sgbm_share']['bad3']:.1f} %" if s else ""
        print(f"{name}: AUC of bad-3: {line}{extra}")
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    plot(results, a.out)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)
    print(f"wrote {a.out}")
    return results


if __name__ == "__main__":
    main()
