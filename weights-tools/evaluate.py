"""Accuracy of StereoDRNet weight files and checkpoints, and of OpenCV StereoSGBM, on the
synthetic test set and the real pairs Motorcycle and Aloe (the sets and methods are described
in drnet_tools/evaluation.py).

    python3 weights-tools/evaluate.py --sgbm --weights weights/drnet-default.safetensors \
        --synth-count 50 --threads 1 --markdown
"""
import argparse
import json
import os

from drnet_tools.evaluation import NetworkMethod, REAL_PAIRS, evaluate, load_network, sgbm, to_markdown


def main(argv=None):
    p = argparse.ArgumentParser(description="Evaluate StereoDRNet weights and SGBM (EPE, bad-1/2/3, D1)")
    p.add_argument("--weights", action="append", default=[], help=".safetensors (repeatable)")
    p.add_argument("--ckpt", action="append", default=[], help="training checkpoint (repeatable)")
    p.add_argument("--sgbm", action="store_true", help="include OpenCV StereoSGBM")
    p.add_argument("--synth-count", type=int, default=50)
    p.add_argument("--synth-size", type=int, nargs=2, default=[256, 512], metavar=("H", "W"))
    p.add_argument("--synth-maxdisp", type=int, default=96)
    p.add_argument("--no-motorcycle", action="store_true")
    p.add_argument("--motorcycle-ndisp", type=int, default=REAL_PAIRS["motorcycle"],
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
