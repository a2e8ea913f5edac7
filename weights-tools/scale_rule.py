"""How the engine's automatic scale (``drnet-wgpu --scale auto``) was chosen, and a check of it,
on synthetic scenes only.

For ``--count`` scenes of each kind (``--kinds``: synth.generate's detail x antialias; detail 2
and 3 are scenes with photographs' fine detail per pixel), drawn with disparities under
``--maxdisp`` (48 by default, so that 2x still fits the network's 96), the network runs at each
of ``--scales``; per scene and scale the script records the EPE and bad-3 against the ground
truth and two criteria computed from the input alone: the left-right inconsistency of d3
(engine_ops.lr_consistency: what the engine's rule uses) and a photometric warping error
(SSIM + L1 of the left image against the right one warped by the answer, on the pixels the
network calls visible). It then prints, per kind, the mean EPE / bad-3 of every fixed scale,
of choosing per scene by each criterion among subsets of the scales, and of the oracle.
With ``--auto`` it also runs the evaluation's NetworkMethod(scale="auto"), the rule as the
engine implements it, and prints which scale it chose.

    python3 weights-tools/scale_rule.py --seed-base 3000000 --count 8          # derivation
    python3 weights-tools/scale_rule.py --seed-base 4000000 --count 8 --auto   # held-out check
"""
import argparse
import collections
import itertools
import json
import sys
import time

import numpy as np


def photo_error(left, right, disp, visible):
    import cv2

    g = np.array([0.299, 0.587, 0.114])
    gl, gr = (left @ g).astype(np.float32), (right @ g).astype(np.float32)
    h, w = disp.shape
    mx = (np.arange(w, dtype=np.float32)[None] - disp).astype(np.float32)
    my = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)).astype(np.float32)
    wr = cv2.remap(gr, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    mu = lambda x: cv2.blur(x, (3, 3))
    ma, mb = mu(gl), mu(wr)
    va, vb, cab = mu(gl * gl) - ma * ma, mu(wr * wr) - mb * mb, mu(gl * wr) - ma * mb
    ssim = ((2 * ma * mb + 1e-4) * (2 * cab + 9e-4)) / ((ma * ma + mb * mb + 1e-4) * (va + vb + 9e-4))
    e = 0.85 * np.clip((1 - ssim) / 2, 0, 1) + 0.15 * np.abs(gl - wr)
    m = (mx >= 0) & visible
    return float(e[m].mean()) if m.any() else float("inf")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--weights", default="weights/drnet-default.safetensors")
    p.add_argument("--seed-base", type=int, default=3_000_000)
    p.add_argument("--count", type=int, default=8, help="scenes per kind")
    p.add_argument("--kinds", nargs="+", default=["1x1", "1x2", "2x1", "3x1"], help="DETAILxANTIALIAS")
    p.add_argument("--size", type=int, nargs=2, default=[256, 512], metavar=("H", "W"))
    p.add_argument("--maxdisp", type=int, default=48, help="the scenes' disparity range")
    p.add_argument("--scales", type=float, nargs="+", default=[1.0, 1.25, 1.5, 2.0])
    p.add_argument("--auto", action="store_true", help="also run NetworkMethod(scale='auto')")
    p.add_argument("--jsonl", default=None, help="append one line per scene and scale here")
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args(argv)

    import torch

    from drnet_tools import synth
    from drnet_tools.engine_ops import lr_consistency
    from drnet_tools.evaluation import RIGHT_D3, NetworkMethod, load_network
    from drnet_tools.metrics import metrics

    torch.set_num_threads(a.threads)
    _, model = load_network(weights=a.weights)
    sink = open(a.jsonl, "a") if a.jsonl else None
    rows = []
    for kind in a.kinds:
        detail, aa = (int(v) for v in kind.split("x"))
        for i in range(a.count):
            seed = a.seed_base + 100 * detail + 10 * aa + i
            sc = synth.generate(seed, a.size[0], a.size[1], a.maxdisp, detail=detail, antialias=aa)
            L, R, gt = sc["left"], sc["right"], sc["disp_left"]
            runs = [(s, NetworkMethod(model, scale=s)) for s in a.scales] + [("auto", NetworkMethod(model, scale="auto"))] * a.auto
            for s, method in runs:
                t = time.time()
                if s == "auto":
                    d, _ = method(L, R)
                    lr = float("nan")
                else:
                    d, hd = method.at(L, R, s, right_view=True)
                    lr = lr_consistency(hd["disp3"], hd[RIGHT_D3])
                m = metrics(d, gt, maxdisp=a.maxdisp)
                rec = dict(kind=kind, seed=seed, scale=s, epe=m["epe"], bad3=m["bad3"], lr=lr,
                           photo=photo_error(L, R, d, np.ones_like(d, bool)), sec=round(time.time() - t, 2))
                if s == "auto":
                    rec["chosen"] = method.chosen[-1]
                rows.append(rec)
                if sink:
                    sink.write(json.dumps(rec) + "\n")
                    sink.flush()
                print(json.dumps(rec), file=sys.stderr, flush=True)
    report(rows, a.scales)


def report(rows, scales):
    by = collections.defaultdict(dict)
    for r in rows:
        by[(r["kind"], r["seed"])][r["scale"]] = r
    kinds = sorted({k for k, _ in by})
    rules = {f"scale {s:g}": (lambda v, s=s: v[s]) for s in scales}
    for n in range(2, len(scales) + 1):
        for cand in itertools.combinations(scales, n):
            if cand[0] != scales[0]:
                continue
            names = "/".join(f"{c:g}" for c in cand)
            for crit in ("lr", "photo"):
                rules[f"least {crit} of {names}"] = lambda v, c=cand, k=crit: min((v[s] for s in c), key=lambda r: r[k])
    rules["oracle (least EPE)"] = lambda v: min((v[s] for s in scales), key=lambda r: r["epe"])
    if any("auto" in v for v in by.values()):
        rules["NetworkMethod(scale='auto')"] = lambda v: v["auto"]
    print("| rule | " + " | ".join(f"kind {k} EPE / bad-3" for k in kinds) + " | all EPE / bad-3 |")
    print("|---|" + "---|" * (len(kinds) + 1))
    for name, pick in rules.items():
        cells = []
        for k in kinds + ["all"]:
            sel = [pick(v) for (kk, _), v in by.items() if k in ("all", kk)]
            cells.append(f"{np.mean([r['epe'] for r in sel]):.2f} / {np.mean([r['bad3'] for r in sel]):.1f}")
        print(f"| {name} | " + " | ".join(cells) + " |")
    chosen = [v["auto"]["chosen"] for v in by.values() if "auto" in v]
    if chosen:
        print(f"\nauto chose: " + ", ".join(f"{s:g} x{chosen.count(s)}" for s in sorted(set(chosen))))


if __name__ == "__main__":
    main()
