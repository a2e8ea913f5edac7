"""Model card of a StereoDRNet weight file: measured accuracy, learning curve, verdict.

One command regenerates every figure of ``weights/README.md``:

    python3 weights-tools/model_card.py --weights weights/drnet-default.safetensors \
        --log-dir DIR --threads 1

* accuracy: evaluate.py's ``evaluate()`` (its ``metrics``, ``sgbm``, ``load_network`` and
  ``run_network``) on ``--synth-count`` held-out synthetic scenes (seeds
  evaluate.TEST_SEED_BASE.., ``--synth-size``, maxdisp = the file's config) and on the
  Middlebury 2014 "Motorcycle" pair shipped with scikit-image, the weight file beside
  OpenCV StereoSGBM on the same pairs;
* learning curve: ``DIR/train_log.csv`` (one row per ``--log-every`` steps, each the mean
  over those steps), ``DIR/val_log.csv`` and ``DIR/train.log`` (the run's config, arguments
  and checkpoint saves) as train.py writes them, binned every ``--window`` steps;
  ``learning_curve.png`` when matplotlib is importable (skipped otherwise);
* the training step of the weight file: ``--step``, else the file's ``train_step``
  metadata (train.py ``--export`` writes it), else the checkpoint ``DIR/ckpt_latest.pt``
  when its tensors equal the file's (after rounding to the file's dtype), else the last
  checkpoint save logged before the file's modification time (stated as such in the card).

Writes ``README.md``, ``model_card.json`` (every figure, machine-readable) and the PNG into
``--out-dir`` (default: the weight file's folder). ``--reuse-eval`` takes the accuracy
figures from an existing ``model_card.json`` when it was made for the same file (same
SHA-256) and settings, so the card can be re-rendered in seconds.

No path of the machine that ran the training goes into the outputs: the log folder is
written as ``DIR``.
"""
from __future__ import annotations

import argparse
import csv
import functools
import hashlib
import json
import math
import os
import re
import string
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, HERE)

TRAIN_CSV, VAL_CSV, TRAIN_STDOUT = "train_log.csv", "val_log.csv", "train.log"

# The paper-style reference budgets quoted in the verdict.
PSMNET_SAMPLES = 10 * 35_454  # PSMNet: 10 SceneFlow epochs (35,454 training pairs), batch 12, 256x512 crops


# ----------------------------------------------------------------------------- logs

def _num(v):
    if v is None:
        return None
    v = str(v).strip()
    if v == "":
        return None
    try:
        f = float(v)
    except ValueError:
        return v
    return int(f) if re.fullmatch(r"-?\d+", v) else f


def read_csv_rows(path):
    """Rows of a CSV as dicts of numbers (strings kept where not numeric); [] if absent."""
    if not path or not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return [{k: _num(v) for k, v in r.items()} for r in csv.DictReader(f)]


def dedupe_steps(rows):
    """Rows sorted by step, keeping the last row logged for a step (a resumed run redoes the
    steps after its last checkpoint and logs them again)."""
    by = {}
    for r in rows:
        if isinstance(r.get("step"), (int, float)):
            by[int(r["step"])] = r
    return [by[s] for s in sorted(by)]


def lr_segments(train_rows, warmup=0):
    """The learning rate as the log recorded it: [{"from", "to", "lr"}] over runs of logged
    steps at one rate (rows up to the warm-up's end merge into one segment with lr None)."""
    segs = []
    for r in dedupe_steps(train_rows):
        lr, st = r.get("lr"), int(r["step"])
        if not isinstance(lr, (int, float)):
            continue
        key = None if st <= warmup else float(f"{lr:.4g}")
        if segs and segs[-1]["lr"] == key:
            segs[-1]["to"] = st
        else:
            segs.append({"from": segs[-1]["to"] + 1 if segs else 1, "to": st, "lr": key})
    return segs


def parse_train_stdout(path):
    """train.py's stdout: the last 'config {...}' and 'args {...}' (a resume logs them again),
    the checkpoint saves (steps, in order), the number of starts and where the batch norms were
    frozen (train.py --freeze-bn-at: {"step", "batches"}, else None), and per start the step it
    resumed at and its --amp / --channels-last / --dist-loss / --antialias-mix options ("runs")."""
    out = {"config": None, "args": None, "saves": [], "starts": 0, "bn_frozen": None, "runs": []}
    if not path or not os.path.exists(path):
        return out
    resumed_at = 0
    with open(path, errors="replace") as f:
        for line in f:
            line = line.rstrip("\n")
            m = re.match(r"resuming from .* at step (\d+)\s*$", line)
            if m:
                resumed_at = int(m.group(1))
            if line.startswith("config {"):
                out["starts"] += 1
                js = line[len("config "):]
                js = js[: js.rfind("}") + 1] if ";" in js else js
                try:
                    out["config"] = json.loads(js)
                except json.JSONDecodeError:
                    pass
            elif line.startswith("args {"):
                try:
                    out["args"] = json.loads(line[len("args "):])
                except json.JSONDecodeError:
                    continue
                # one entry a start: where it began and its numeric options
                a = out["args"]
                out["runs"].append({"from_step": resumed_at, "amp": bool(a.get("amp")),
                                    "channels_last": bool(a.get("channels_last")),
                                    "dist_loss": float(a.get("dist_loss") or 0.0),
                                    "dist_sigma": a.get("dist_sigma"), "dist_stride": a.get("dist_stride"),
                                    "antialias_mix": float(a.get("antialias_mix") or 0.0)})
                resumed_at = 0
            else:
                m = re.match(r"saved .* at step (\d+)\s*$", line)
                if m:
                    out["saves"].append(int(m.group(1)))
                m = re.match(r"step (\d+): batch norms frozen, statistics averaged over (\d+) batches", line)
                if m:
                    out["bn_frozen"] = {"step": int(m.group(1)), "batches": int(m.group(2))}
    return out


def _wmean(rows, key, w):
    vals = [(r.get(key), wi) for r, wi in zip(rows, w)]
    vals = [(v, wi) for v, wi in vals if isinstance(v, (int, float)) and math.isfinite(v)]
    if not vals:
        return None
    return sum(v * wi for v, wi in vals) / sum(wi for _, wi in vals)


def window_table(rows, window=100):
    """Bins of `window` steps over train_log rows: each row is a mean over the steps since
    the previous row, so bins weight rows by the steps they cover. Returns dicts with
    step (last logged step of the bin), steps (steps covered), hours (elapsed training time
    at that step), lr, loss, epe, bad3, step_s."""
    rows = dedupe_steps(rows)
    bins, cur, wts, prev = [], [], [], 0
    for r in rows:
        s = int(r["step"])
        k = max(0, (s - 1) // window)
        if cur and k != max(0, (int(cur[-1]["step"]) - 1) // window):
            bins.append((cur, wts))
            cur, wts = [], []
        cur.append(r)
        wts.append(max(1, s - prev))
        prev = s
    if cur:
        bins.append((cur, wts))
    out = []
    for rs, w in bins:
        last = rs[-1]
        el = last.get("elapsed_s")
        out.append({"step": int(last["step"]), "steps": int(sum(w)),
                    "hours": (el / 3600.0) if isinstance(el, (int, float)) else None,
                    "lr": last.get("lr"), "loss": _wmean(rs, "loss", w), "epe": _wmean(rs, "epe", w),
                    "bad3": _wmean(rs, "bad3", w), "step_s": _wmean(rs, "step_s", w)})
    return out


def auto_window(rows, window=100, max_rows=30):
    """`window` rounded up (to a multiple of 100 past 100) so the table has <= max_rows rows."""
    if not rows:
        return window
    last = max(int(r["step"]) for r in rows if isinstance(r.get("step"), (int, float)))
    while last / window > max_rows:
        window = window * 2 if window < 100 else window + 100 * max(1, window // 500)
    return window


def val_table(rows, train_rows=()):
    """Validation rows (deduped by step) with the elapsed hours at that step (from the
    training log: the last train row at or before the step)."""
    tr = dedupe_steps(train_rows)
    out = []
    for r in dedupe_steps(rows):
        s = int(r["step"])
        before = [t for t in tr if int(t["step"]) <= s and isinstance(t.get("elapsed_s"), (int, float))]
        row = {k: v for k, v in r.items() if k != "time"}
        row["hours"] = before[-1]["elapsed_s"] / 3600.0 if before else None
        out.append(row)
    return out


def elapsed_at(train_rows, step):
    before = [t for t in dedupe_steps(train_rows) if int(t["step"]) <= step
              and isinstance(t.get("elapsed_s"), (int, float))]
    return float(before[-1]["elapsed_s"]) if before else None


def fit_power_law(bins, key="epe", min_step=1):
    """Least-squares fit of log(value) = log(a) - b log(step) over bins with step >= min_step.
    Returns {a, b, r2, points} or None (fewer than 3 points)."""
    pts = [(b["step"], b[key]) for b in bins if b["step"] >= min_step and b.get(key) and b[key] > 0]
    if len(pts) < 3:
        return None
    x = np.log([p[0] for p in pts])
    y = np.log([p[1] for p in pts])
    slope, icpt = np.polyfit(x, y, 1)
    pred = icpt + slope * x
    ss = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - float(((y - pred) ** 2).sum()) / ss if ss > 0 else 0.0
    return {"a": float(math.exp(icpt)), "b": float(-slope), "r2": r2, "points": len(pts),
            "from_step": int(pts[0][0]), "to_step": int(pts[-1][0])}


def law_at(fit, step):
    """The fitted power law's value at `step`."""
    return fit["a"] * step ** -fit["b"]


def steps_to(fit, target):
    """Step at which the fitted power law reaches `target` (None if it never decreases)."""
    if not fit or fit["b"] <= 0.02 or target <= 0:
        return None
    return float((fit["a"] / target) ** (1.0 / fit["b"]))


def train_command(args, defaults=None, ckpt_dir="DIR"):
    """The train.py command line equivalent to a logged `args` dict: every argument that
    differs from train.py's default plus the ones that define the recipe, in train.py's
    order; the checkpoint folder and any other absolute path are replaced by placeholders."""
    if defaults is None:
        import train

        defaults = vars(train.parse_args(["--ckpt-dir", "x"]))
    always = {"maxdisp", "feature_blocks", "crop", "batch", "lr", "warmup", "threads", "log_every",
              "val_count", "save_every_min"}
    parts = ["python3 weights-tools/train.py", f"--ckpt-dir {ckpt_dir}"]
    for k, dv in defaults.items():
        if k == "ckpt_dir" or k not in args:
            continue
        v = args[k]
        if v == dv and k not in always:
            continue
        flag = "--" + k.replace("_", "-")
        if isinstance(v, bool):
            if v:
                parts.append(flag)
            continue
        if v is None:
            continue
        if isinstance(v, list):
            if not v:
                continue
            parts.append(flag + " " + " ".join(_fmt_arg(x) for x in v))
        else:
            parts.append(f"{flag} {_fmt_arg(v)}")
    return " ".join(parts)


def _fmt_arg(v):
    if isinstance(v, float):
        if v == int(v) and abs(v) < 1e6 and not (0 < abs(v) < 1):
            return str(int(v))
        return f"{v:g}"
    s = str(v)
    if os.path.isabs(s):
        return "PATH"
    return s


def sanitize_args(args, ckpt_dir="DIR"):
    if not args:
        return args
    out = {}
    for k, v in args.items():
        if k == "ckpt_dir":
            v = ckpt_dir
        elif isinstance(v, str) and os.path.isabs(v):
            v = "PATH"
        out[k] = v
    return out


# ----------------------------------------------------------------------------- weight file

def file_info(path):
    from safetensors import safe_open

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    with safe_open(path, framework="pt") as f:
        meta = dict(f.metadata() or {})
        n = sum(int(np.prod(f.get_slice(k).get_shape())) for k in f.keys())
    return {"file": display_path(path), "bytes": os.path.getsize(path), "sha256": h.hexdigest(),
            "metadata": meta, "config": json.loads(meta["config"]) if "config" in meta else None,
            "tensor_elements": n}


def display_path(path):
    ap = os.path.abspath(path)
    if ap.startswith(REPO + os.sep):
        return os.path.relpath(ap, REPO)
    return os.path.basename(ap)


def ckpt_matches(weights_path, ckpt_path):
    """(True, step, elapsed_s) if the checkpoint's tensors, rounded to the file's dtype, equal
    the file's; (False, step, None) otherwise; None if the checkpoint is unreadable."""
    import torch
    from safetensors.torch import load_file

    try:
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    except Exception:
        return None
    sd = ck.get("model", {})
    w = load_file(weights_path)
    ok = bool(w) and all(k in sd and tuple(sd[k].shape) == tuple(v.shape) and
                         torch.equal(sd[k].to(v.dtype), v) for k, v in w.items())
    return ok, int(ck.get("step", -1)), (float(ck["elapsed_s"]) if ok and "elapsed_s" in ck else None)


def save_times(train_rows, saves):
    """Approximate local time of each logged checkpoint save: the time of the last train row
    at or before the saved step (a save follows its step within seconds)."""
    tr = [r for r in dedupe_steps(train_rows) if isinstance(r.get("time"), str)]
    out = []
    for s in saves:
        before = [r for r in tr if int(r["step"]) <= s]
        if before:
            r = before[-1]
            try:
                t = time.mktime(time.strptime(r["time"], "%Y-%m-%d %H:%M:%S"))
            except ValueError:
                continue
            sps = r.get("step_s") if isinstance(r.get("step_s"), (int, float)) else 0.0
            out.append((s, t + (s - int(r["step"])) * sps))
    return out


def identify_step(weights_path, meta, log_dir, train_rows, saves, step_arg=None):
    """(step, elapsed_s, how) of the weight file (see the module docstring)."""
    if step_arg is not None:
        return step_arg, elapsed_at(train_rows, step_arg), "given on the command line"
    if meta.get("train_step", "").strip().isdigit():
        st = int(meta["train_step"])
        el = float(meta["train_elapsed_s"]) if meta.get("train_elapsed_s") else elapsed_at(train_rows, st)
        return st, el, "from the file's train_step metadata"
    if log_dir:
        ck = os.path.join(log_dir, "ckpt_latest.pt")
        if os.path.exists(ck):
            r = ckpt_matches(weights_path, ck)
            if r and r[0]:
                return r[1], (r[2] if r[2] is not None else elapsed_at(train_rows, r[1])), \
                    "its tensors equal the run's latest checkpoint"
    st = save_times(train_rows, saves)
    if st:
        mt = os.path.getmtime(weights_path)
        if st[0][1] - 60 <= mt <= st[-1][1] + 3 * 3600:
            before = [s for s, t in st if t <= mt]
            if before:
                s = before[-1]
                return s, elapsed_at(train_rows, s), ("inferred: the last checkpoint save logged before the "
                                                      "file's modification time; the file has no train_step "
                                                      "metadata")
    return None, None, "unknown"


# ----------------------------------------------------------------------------- evaluation

# The same file with the engine's mode-window regression (`--mode-window 4`), that through
# the engine's weighted median filter (`--mode-window 4 --median 10`), and with the engine's
# sub-pixel refinement before the filter (`--mode-window 4 --subpixel --median 10`).
MODE_WINDOW = 4
MEDIAN = 10
WINDOWED = f"StereoDRNet +-{MODE_WINDOW}"
FILTERED = f"StereoDRNet +-{MODE_WINDOW} median {MEDIAN}"
POLISHED = f"StereoDRNet +-{MODE_WINDOW} subpixel median {MEDIAN}"
POLISHED_FLAGS = f"--mode-window {MODE_WINDOW} --subpixel --median {MEDIAN}"
SCALE = 1.5
SCALED = f"StereoDRNet x{SCALE:g}"
SCALED_WINDOWED = f"StereoDRNet +-{MODE_WINDOW} x{SCALE:g}"
# the other scales the card shows for the network alone (real pairs only)
SCALE_SWEEP = (1.25, 1.35)
METHOD_LABELS = {"StereoDRNet": "**this file**", WINDOWED: f"this file, `--mode-window {MODE_WINDOW}`",
                 FILTERED: f"this file, `--mode-window {MODE_WINDOW} --median {MEDIAN}`",
                 POLISHED: f"this file, `{POLISHED_FLAGS}`",
                 SCALED: f"this file, `--scale {SCALE:g}`",
                 SCALED_WINDOWED: f"this file, `--scale {SCALE:g} --mode-window {MODE_WINDOW}`",
                 "SGBM": "OpenCV SGBM"}


def run_evaluation(weights, synth_count, synth_hw, maxdisp, device="cpu", motorcycle_ndisp=64):
    import evaluate as ev

    cfg, model = ev.load_network(weights=weights, device=device)
    methods = {
        "StereoDRNet": ev.NetworkMethod(model, device),
        WINDOWED: ev.NetworkMethod(model, device, mode_window=MODE_WINDOW),
        FILTERED: ev.NetworkMethod(model, device, mode_window=MODE_WINDOW, median=MEDIAN),
        POLISHED: ev.NetworkMethod(model, device, mode_window=MODE_WINDOW, median=MEDIAN, subpixel=True),
        SCALED: ev.NetworkMethod(model, device, scale=SCALE),
        SCALED_WINDOWED: ev.NetworkMethod(model, device, mode_window=MODE_WINDOW, scale=SCALE),
        **{f"StereoDRNet x{sc:g}": ev.NetworkMethod(model, device, scale=sc) for sc in SCALE_SWEEP},
        "SGBM": lambda l, r, md: ev.sgbm(l, r, md),
    }
    t = time.time()
    res = ev.evaluate(methods, synth_count, tuple(synth_hw), maxdisp, True, motorcycle_ndisp)
    return res, time.time() - t


# ----------------------------------------------------------------------------- rendering

def _f(v, fmt="{:.2f}", none="-"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return none
    return fmt.format(v)


def accuracy_table(res):
    sets = [("synth_all", "synthetic test, All"), ("synth_noc", "synthetic test, Noc"),
            ("motorcycle", "Motorcycle (All finite GT)"), ("aloe", "Aloe, third size (All finite GT)")]
    lines = ["| set | method | EPE (px) | bad-1 (%) | bad-2 (%) | bad-3 (%) | D1 (%) | pixels |",
             "|---|---|---|---|---|---|---|---|"]
    for key, label in sets:
        for name, nm in METHOD_LABELS.items():
            m = res.get(name, {}).get(key)
            if not m:
                continue
            lines.append(f"| {label} | {nm} | {_f(m['epe'], '{:.3f}')} | {_f(m['bad1'])} | {_f(m['bad2'])} | "
                         f"{_f(m['bad3'])} | {_f(m['d1'])} | {m.get('n', 0):,} |")
    return "\n".join(lines)


def scale_table(res):
    """The network alone at each scale the card ran, on both real pairs, and SGBM."""
    scales = sorted({1.0, SCALE, *SCALE_SWEEP})
    rows = [(f"`--scale {sc:g}`" + (" (default)" if sc == 1.0 else ""), res.get("StereoDRNet" if sc == 1.0 else f"StereoDRNet x{sc:g}", {}))
            for sc in scales] + [("OpenCV SGBM", res.get("SGBM", {}))]
    if not all(r.get("motorcycle") for _, r in rows):
        return ""
    lines = ["| network alone | Motorcycle EPE (px) | Motorcycle bad-3 (%) | Aloe EPE (px) | Aloe bad-3 (%) |",
             "|---|---|---|---|---|"]
    for label, r in rows:
        m, a = r.get("motorcycle", {}), r.get("aloe", {})
        lines.append(f"| {label} | {_f(m.get('epe'), '{:.3f}')} | {_f(m.get('bad3'))} | {_f(a.get('epe'), '{:.3f}')} | "
                     f"{_f(a.get('bad3'))} |")
    return "\n".join(lines)


REGIONS = (("occluded", "occluded in the left view"), ("edges", "non-occluded, within 3 px of a disparity edge"),
           ("interior", "non-occluded, the rest"))


def region_table(res):
    """Motorcycle by kind of pixel (evaluate.region_metrics): each method's EPE, bad-3 and the
    share of its All-pixel EPE that the region carries."""
    lines = ["| pixels | share | method | EPE (px) | bad-3 (%) | part of the All EPE (px) |",
             "|---|---|---|---|---|---|"]
    for key, label in REGIONS:
        for name in ("StereoDRNet", "SGBM"):
            reg = res.get(name, {}).get("motorcycle_regions", {}).get(key)
            tot = res.get(name, {}).get("motorcycle", {}).get("n")
            if not reg or not tot:
                continue
            nm = METHOD_LABELS[name]
            share = reg["n"] / tot
            lines.append(f"| {label} | {share * 100:.1f} % | {nm} | {_f(reg['epe'], '{:.3f}')} | {_f(reg['bad3'])} | "
                         f"{_f(reg['epe'] * share, '{:.3f}')} |")
    return "\n".join(lines)


def phase_table(res):
    """Motorcycle interior pixels by the gt's distance to the nearest cost-volume plane
    (evaluate.plane_phase_metrics): each method's EPE there and where its predictions fall."""
    rows = {name: res.get(name, {}).get("motorcycle_plane_phase") for name in ("StereoDRNet", "SGBM")}
    if not all(rows.values()):
        return ""
    lines = ["| distance to the nearest plane (px) | share of GT | this file: EPE (px) | this file: share of predictions | "
             "SGBM: EPE (px) | SGBM: share of predictions |",
             "|---|---|---|---|---|---|"]
    for a, b in zip(rows["StereoDRNet"], rows["SGBM"]):
        lines.append(f"| {a['lo']:.1f}-{a['hi']:.1f} | {a['gt_share']:.1f} % | {_f(a['epe'], '{:.3f}')} | "
                     f"{a['pred_share']:.1f} % | {_f(b['epe'], '{:.3f}')} | {b['pred_share']:.1f} % |")
    return "\n".join(lines)


HEAD_LABELS = (("disp1", "d1, after the first hourglass"), ("disp2", "d2, after the second"),
               ("disp3", "d3, after the third"), ("disp_refined", "refined (the output)"))


def heads_table(res):
    """Motorcycle EPE / bad-3 of each head (evaluate.evaluate's motorcycle_heads)."""
    heads = res.get("StereoDRNet", {}).get("motorcycle_heads")
    if not heads:
        return ""
    lines = ["| head | EPE (px) | bad-1 (%) | bad-3 (%) |", "|---|---|---|---|"]
    for key, label in HEAD_LABELS:
        if key in heads:
            m = heads[key]
            lines.append(f"| {label} | {_f(m['epe'], '{:.3f}')} | {_f(m['bad1'])} | {_f(m['bad3'])} |")
    return "\n".join(lines)


def curve_table(bins):
    lines = ["| step | hours | lr | train loss | train EPE (px) | train bad-3 (%) | s/step |",
             "|---|---|---|---|---|---|---|"]
    for b in bins:
        lines.append(f"| {b['step']} | {_f(b['hours'])} | {_f(b['lr'], '{:.1e}')} | {_f(b['loss'])} | "
                     f"{_f(b['epe'])} | {_f(b['bad3'], '{:.1f}')} | {_f(b['step_s'], '{:.1f}')} |")
    return "\n".join(lines)


def val_md(vrows):
    lines = ["| step | hours | EPE All | bad-3 All (%) | D1 All (%) | EPE Noc | bad-3 Noc (%) | d3 EPE | occl. acc. (%) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in vrows:
        lines.append(f"| {r['step']} | {_f(r.get('hours'))} | {_f(r.get('all_epe'))} | {_f(r.get('all_bad3'), '{:.1f}')} | "
                     f"{_f(r.get('all_d1'), '{:.1f}')} | {_f(r.get('noc_epe'))} | {_f(r.get('noc_bad3'), '{:.1f}')} | "
                     f"{_f(r.get('d3_epe'))} | {_f(r.get('occ_acc'), '{:.1f}')} |")
    return "\n".join(lines)


def make_plot(bins, vrows, path, snapshot_step=None, sgbm_moto=None, freeze_step=None):
    """learning_curve.png; returns False (and writes nothing) without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:
        return False
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(7.5, 3.0), dpi=90)
    st = [b["step"] for b in bins]
    a1.plot(st, [b["epe"] for b in bins], "o-", ms=3, label="train EPE (window mean)")
    a1.plot(st, [b["loss"] for b in bins], "s-", ms=3, alpha=0.6, label="train loss")
    if vrows:
        a1.plot([r["step"] for r in vrows], [r.get("all_epe") for r in vrows], "^-", ms=4, label="val EPE (All)")
    if sgbm_moto is not None:
        a1.axhline(sgbm_moto, color="k", ls=":", lw=1, label="SGBM EPE, Motorcycle")
    a1.set_yscale("log")
    from matplotlib.ticker import FormatStrFormatter, NullFormatter

    a1.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    a1.yaxis.set_minor_formatter(NullFormatter())
    a1.set_xlabel("step")
    a1.set_ylabel("px / loss")
    a1.legend(fontsize=7)
    a2.plot(st, [b["bad3"] for b in bins], "o-", ms=3, label="train bad-3")
    if vrows:
        a2.plot([r["step"] for r in vrows], [r.get("all_bad3") for r in vrows], "^-", ms=4, label="val bad-3 (All)")
    a2.set_xlabel("step")
    a2.set_ylabel("%")
    a2.set_ylim(0, 100)
    a2.legend(fontsize=7)
    for a in (a1, a2):
        a.grid(alpha=0.3)
        if snapshot_step:
            a.axvline(snapshot_step, color="r", lw=0.8, alpha=0.6)
        if freeze_step:
            a.axvline(freeze_step, color="g", ls="--", lw=0.8, alpha=0.6)
    fig.suptitle("StereoDRNet default weights: learning curve (red: this snapshot"
                 + (", green: batch norms frozen" if freeze_step else "") + ")", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def since(step):
    """'From the start' or 'From step N': when a training option took effect."""
    return "From the start" if step == 0 else f"From step {step}"


# ----------------------------------------------------------------------------- the template

TEMPLATE = os.path.join(HERE, "card_template.md")


class _CardFormatter(string.Formatter):
    """str.format, except that a missing figure (None, NaN) prints as '-'."""

    def format_field(self, value, spec):
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return "-"
        return format(value, spec)


_FORMATTER = _CardFormatter()


@functools.lru_cache(maxsize=None)
def fragments(path=TEMPLATE):
    """The template's fragments: name -> text (see the head of card_template.md)."""
    with open(path) as f:
        lines = f.read().split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    out, name = {}, None
    for line in lines:
        m = re.fullmatch(r"<!-- (\w+) -->", line)
        if m:
            name = m.group(1)
            out[name] = []
        elif name is not None:
            out[name].append(line)
    return {k: "\n".join(v) for k, v in out.items()}


def fill(name, **values):
    """Fragment `name` with its placeholders filled; a line that is only `{x}` is dropped when x is ''."""
    out = []
    for line in fragments()[name].split("\n"):
        m = re.fullmatch(r"\{(\w+)\}", line)
        if m and values.get(m.group(1)) == "":
            continue
        out.append(_FORMATTER.vformat(line, (), values))
    return "\n".join(out)


def fill_if(cond, name, **values):
    """fill(name, ...) when cond holds, else ''."""
    return fill(name, **values) if cond else ""


def _beats(m, ref):
    return m["epe"] < ref["epe"] and m["bad3"] < ref["bad3"]


def _beats_word(b):
    return "beats" if b else "does not beat"


def _q(step):
    return step if step is not None else "?"


def summary_text(res, step, hours):
    """The summary under the card's title (empty without Motorcycle figures)."""
    mdr, msg = res.get("StereoDRNet", {}).get("motorcycle"), res.get("SGBM", {}).get("motorcycle")
    if not (mdr and msg):
        return ""
    beats = _beats(mdr, msg)
    early = step is not None and step < 20000
    row = lambda name: res.get(name, {}).get("motorcycle")
    mw, mf, mp, ms = row(WINDOWED), row(FILTERED), row(POLISHED), row(SCALED)
    return fill(
        "summary", snapshot="An **early training snapshot**" if early else "A training snapshot", step=_q(step),
        hours=hours, epe=mdr["epe"], bad3=mdr["bad3"], sgbm_epe=msg["epe"], sgbm_bad3=msg["bad3"],
        beats=_beats_word(beats),
        target="(the target)" if beats else "(the target of the project); see the verdict below",
        windowed=fill_if(mw, "summary_windowed", mode_window=MODE_WINDOW, **(mw or {})),
        filtered=fill_if(mf, "summary_filtered", mode_window=MODE_WINDOW, median=MEDIAN, **(mf or {})),
        polished=fill_if(mp, "summary_polished", polished_flags=POLISHED_FLAGS, **(mp or {})),
        scaled=fill_if(ms, "summary_scaled", scale=SCALE, beats=ms and _beats_word(_beats(ms, msg)), **(ms or {})))


def recipe_values(tr):
    """The placeholders of the card's training recipe."""
    args = tr.get("args") or {}
    dist = [fill("dist_loss_on", since=since(d["from_step"]), weight=d["weight"], sigma=d["sigma"], stride=d["stride"])
            if d["weight"] else fill("dist_loss_off", since=since(d["from_step"])) for d in tr.get("dist_loss") or []]
    segs = tr.get("lr_segments") or []
    if len([g for g in segs if g["lr"] is not None]) > 1:
        parts = [f"steps {g['from']}-{g['to']}: " + ("linear warm-up" if g["lr"] is None else f"{g['lr']:g}") for g in segs]
        lr = fill("lr_logged", segments="; ".join(parts), clip_grad=args.get("clip_grad", "?"))
    else:
        ms = args.get("lr_milestones") or []
        lr = fill("lr_schedule", lr=_fmt_arg(args.get("lr", "?")), warmup=args.get("warmup", "?"),
                  decay=f"x {args.get('lr_gamma')} at steps {', '.join(map(str, ms))}" if ms else "then constant (no decay yet)",
                  clip_grad=args.get("clip_grad", "?"))
    fr = tr.get("bn_frozen")
    bn = "batch norm in training mode"
    if fr:
        stats = f"averaged once over {fr['batches']} training crops" if fr["batches"] else "kept as loaded"
        bn = fill("bn_frozen", step=fr["step"], stats=stats)
    crop = args.get("crop") or ["?", "?"]
    return {"dist_loss": "\n".join(dist), "learning_rate": lr, "crop_h": crop[0], "crop_w": crop[1],
            "batch": args.get("batch", "?"), "precision": tr.get("precision") or "float32", "batch_norm": bn}


def accuracy_values(ev):
    """The placeholders of the card's accuracy section (tables and method notes)."""
    res = ev.get("results", {})
    dr, sg = res.get("StereoDRNet", {}), res.get("SGBM", {})
    mdr, msg, mal = dr.get("motorcycle", {}), sg.get("motorcycle", {}), dr.get("aloe")
    st, phase, heads = scale_table(res), phase_table(res), heads_table(res)
    hw = ev.get("synth_hw", ["?", "?"])
    maxdisp = ev.get("maxdisp")
    threads = ev.get("threads")
    return {
        "accuracy_table": accuracy_table(res), "scale_table": fill_if(st, "scale_table", table=st),
        "synth_count": ev.get("synth_count"), "synth_h": hw[0], "synth_w": hw[1], "maxdisp": maxdisp,
        "motorcycle_pixels": mdr.get("n", 0),
        "aloe_note": fill_if(mal, "aloe_note", pixels=(mal or {}).get("n", 0)),
        "scale_note": fill_if(res.get(SCALED), "scale_note", scale=SCALE, maxdisp=maxdisp),
        "motorcycle_ndisp": ev.get("motorcycle_ndisp"),
        "sgbm_synth_density": sg.get("synth_density_before_fill"),
        "sgbm_motorcycle_density": sg.get("motorcycle_density_before_fill"),
        "mode_window_note": fill_if(res.get(WINDOWED), "mode_window_note", mode_window=MODE_WINDOW),
        "median_note": fill_if(res.get(FILTERED), "median_note", median=MEDIAN),
        "subpixel_note": fill_if(res.get(POLISHED), "subpixel_note"),
        "regions": fill_if(dr.get("motorcycle_regions") and sg.get("motorcycle_regions"), "regions",
                           table=region_table(res) if dr.get("motorcycle_regions") else ""),
        "plane_phase": fill_if(phase, "plane_phase", table=phase),
        "heads": fill_if(heads, "heads", table=heads),
        "synth_is_hard": fill_if(dr.get("synth_all") and sg.get("synth_all"), "synth_is_hard", maxdisp=maxdisp,
                                 sgbm_synth_epe=sg.get("synth_all", {}).get("epe"), sgbm_motorcycle_epe=msg.get("epe")),
        "timing": fill_if(mdr.get("seconds") is not None, "timing", threads=threads,
                          thread_word="thread" if threads == 1 else "threads", network_s=mdr.get("seconds"),
                          sgbm_s=msg.get("seconds")),
    }


def learning_curve_text(tr, plot):
    bins, vrows = tr.get("curve", []), tr.get("val", [])
    if not bins:
        return fill("no_learning_curve")
    args = tr.get("args") or {}
    crop = args.get("crop") or ["?", "?"]
    return fill("learning_curve", window=tr.get("window"), curve_table=curve_table(bins),
                validation=fill_if(vrows, "validation", val_every=args.get("val_every", "?"),
                                   val_count=args.get("val_count", "?"), crop_h=crop[0], crop_w=crop[1],
                                   table=val_md(vrows) if vrows else ""),
                plot=fill_if(plot, "plot"))


def render_card(card):
    """weights/README.md from the card dict (model_card.json) and card_template.md."""
    info, ev, tr = card["weights"], card["evaluation"], card["training"]
    step, hours = tr.get("snapshot_step"), tr.get("snapshot_hours")
    scene = tr.get("scene_hw") or ["?", "?"]
    starts = tr.get("starts") or 0
    hist = card.get("history") or []
    resume = (tr.get("command") or "python3 weights-tools/train.py --ckpt-dir DIR").replace(
        "--ckpt-dir DIR", "--ckpt-dir NEWDIR", 1) + " --init-weights weights/drnet-default.safetensors"
    return fill(
        "card", command=card["command"], summary=summary_text(ev.get("results", {}), step, hours),
        file=info["file"], megabytes=info["bytes"] / 1e6, dtype=info["metadata"].get("dtype", "?"),
        tensor_elements=info["tensor_elements"], sha256=info["sha256"],
        config_json=json.dumps(info.get("config") or {}, sort_keys=True), scene_h=scene[0], scene_w=scene[1],
        antialias="\n".join(fill("antialias_on", since=since(r["from_step"]), percent=r["share"] * 100, share=r["share"])
                            if r["share"] else fill("antialias_off", since=since(r["from_step"]))
                            for r in tr.get("antialias_mix") or []),
        **recipe_values(tr), step=_q(step), step_source=tr.get("snapshot_step_source", ""), hours=hours,
        log_last_step=tr.get("log_last_step", "?"), log_last_hours=tr.get("log_last_hours"),
        mean_step_s=tr.get("mean_step_s"), recent_step_s=tr.get("recent_step_s"), hardware=tr.get("hardware"),
        command_intro=fill("command_restarted", starts=starts) if starts > 1 else fill("command_single"),
        train_command=tr.get("command") or "(no train.log found)", **accuracy_values(ev),
        history=fill_if(len(hist) > 1, "history", table=history_md(hist)),
        learning_curve=learning_curve_text(tr, card.get("plot")), verdict="\n\n".join(card["verdict"]),
        resume_command=resume)


def later_snapshots_text(card, mdr, sdr, step, law):
    """How the snapshots measured after this file (the history table) compare with `law`, the
    power law through this file's Motorcycle EPE, and whether any of them is better."""
    later = [h for h in card.get("history") or []
             if (h.get("step") or 0) > step and h.get("motorcycle") and h.get("sha256") != card["weights"]["sha256"]]
    if not later:
        return ""
    parts = [f"step {h['step']}: {h['motorcycle']['epe']:.2f} px measured, {law_at(law, h['step']):.2f} predicted"
             for h in later]
    none_better = ""
    if all(h["motorcycle"]["epe"] >= mdr["epe"] for h in later):
        synth = bool(sdr) and all((h.get("synth_all") or {}).get("epe", float("inf")) >= sdr["epe"] for h in later)
        none_better = fill("verdict_later_none_better", synthetic=" or on the synthetic test set" if synth else "")
    return fill("verdict_later", snapshots="; ".join(parts), none_better=none_better)


def verdict(card):
    """The verdict's paragraphs (kept in model_card.json)."""
    ev, tr = card["evaluation"], card["training"]
    res = ev.get("results", {})
    mdr = res.get("StereoDRNet", {}).get("motorcycle")
    msg = res.get("SGBM", {}).get("motorcycle")
    sdr = res.get("StereoDRNet", {}).get("synth_all")
    ssg = res.get("SGBM", {}).get("synth_all")
    if not (mdr and msg):
        return [fill("verdict_no_motorcycle")]
    beats = _beats(mdr, msg)
    ms = res.get(SCALED, {}).get("motorcycle")
    beats_scaled = bool(ms) and _beats(ms, msg)
    step = tr.get("snapshot_step")
    batch = (tr.get("args") or {}).get("batch", "?")
    status = "reached" if beats else (f"reached with `--scale {SCALE:g}`" if beats_scaled else "not reached")
    out = [fill("verdict_target", status=status, epe=mdr["epe"], bad3=mdr["bad3"], sgbm_epe=msg["epe"],
                sgbm_bad3=msg["bad3"], scaled=fill_if(ms, "verdict_target_scaled", scale=SCALE, **(ms or {})),
                synthetic=fill_if(sdr and ssg, "verdict_target_synthetic", **(sdr or {}),
                                  sgbm_epe=(ssg or {}).get("epe"), sgbm_bad3=(ssg or {}).get("bad3")))]
    if ms:
        al, asg = res.get(SCALED, {}).get("aloe"), res.get("SGBM", {}).get("aloe")
        al1 = res.get("StereoDRNet", {}).get("aloe")
        aloe = ""
        if al and asg and al1:
            aloe = fill("verdict_scale_aloe", epe=al["epe"], bad3=al["bad3"], default_epe=al1["epe"],
                        default_bad3=al1["bad3"], sgbm_epe=asg["epe"], sgbm_bad3=asg["bad3"],
                        beats=_beats_word(_beats(al, asg)))
        out.append(fill("verdict_scale", scale=SCALE, maxdisp=ev.get("maxdisp"), aloe=aloe))
    mp = res.get(POLISHED, {}).get("motorcycle")
    if mp:
        out.append(fill("verdict_polished", polished_flags=POLISHED_FLAGS, epe=mp["epe"], bad3=mp["bad3"],
                        beats=_beats_word(_beats(mp, msg)), alone="does too" if beats else "does not"))
    if not beats and not beats_scaled:
        out.append(fill("verdict_early", step=_q(step), crop=tr.get("crop_str", ""), batch=batch))
    fit = tr.get("fit")
    sps = tr.get("recent_step_s") or tr.get("mean_step_s")
    if fit and step:
        law = {"a": mdr["epe"] * step ** fit["b"], "b": fit["b"]}  # the fit's slope through this file's EPE
        need = steps_to(law, msg["epe"])
        projection = ""
        if need and not beats:
            hrs = need * sps / 3600 if sps else None
            projection = fill("verdict_projection", epe=mdr["epe"], step=step, sgbm_epe=msg["epe"], steps=need,
                              batch=batch, time=fill_if(hrs, "verdict_projection_time", hours=hrs,
                                                        days=hrs and hrs / 24, step_s=sps))
        elif not need:
            projection = fill("verdict_too_flat")
        out.append(fill("verdict_fit", basis=fit.get("basis", ""), from_step=fit["from_step"], to_step=fit["to_step"],
                        points=fit["points"], b=fit["b"], r2=fit["r2"], projection=projection,
                        later=later_snapshots_text(card, mdr, sdr, step, law)))
    else:
        out.append(fill("verdict_no_fit"))
    out.append(fill("verdict_reference", psmnet_kcrops=PSMNET_SAMPLES / 1e3,
                    cpu_days=fill_if(sps, "verdict_reference_cpu", psmnet_kcrops=PSMNET_SAMPLES / 1e3, step_s=sps,
                                     crop=tr.get("crop_str", ""), days=sps and PSMNET_SAMPLES * sps / 3600 / 24)))
    if not beats:
        out.append(fill("verdict_budget", scaled_note=fill_if(beats_scaled, "verdict_budget_scaled", scale=SCALE)))
    return out


def history_entry(card):
    res = card["evaluation"].get("results") or {}
    tr = card["training"]
    e = {"sha256": card["weights"]["sha256"], "step": tr.get("snapshot_step"), "hours": tr.get("snapshot_hours")}
    for name, key in (("StereoDRNet", "motorcycle"), ("StereoDRNet", "synth_all")):
        m = res.get(name, {}).get(key)
        if m:
            e[key] = {k: m[k] for k in ("epe", "bad3", "d1")}
    return e


def update_history(json_path, card):
    """Every weight file a card was written for in this folder (one entry per SHA-256): the
    Motorcycle and synthetic figures of earlier snapshots, kept from the previous model_card.json."""
    hist = []
    if os.path.exists(json_path):
        try:
            with open(json_path) as f:
                old = json.load(f)
            hist = list(old.get("history") or [])
            if old.get("weights", {}).get("sha256") and old.get("evaluation", {}).get("results"):
                hist.append(history_entry(old))
        except (OSError, ValueError, KeyError):
            hist = []
    cur = history_entry(card)
    by = {h["sha256"]: h for h in hist if isinstance(h, dict) and "sha256" in h and "motorcycle" in h}
    if "motorcycle" in cur:
        by[cur["sha256"]] = cur
    return sorted(by.values(), key=lambda h: (h.get("step") is None, h.get("step") or 0))


def history_md(hist):
    lines = ["| step | hours | Motorcycle EPE | Motorcycle bad-3 (%) | synthetic EPE (All) | synthetic bad-3 (%) |",
             "|---|---|---|---|---|---|"]
    for h in hist:
        m, sy = h.get("motorcycle", {}), h.get("synth_all", {})
        lines.append(f"| {h.get('step', '?')} | {_f(h.get('hours'))} | {_f(m.get('epe'))} | {_f(m.get('bad3'), '{:.1f}')} | "
                     f"{_f(sy.get('epe'))} | {_f(sy.get('bad3'), '{:.1f}')} |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- main

def precision_text(runs, upto=None):
    """'float32', or where bfloat16 autocast (--amp) and channels-last weights came in, from
    parse_train_stdout's runs (starts that resumed past the snapshot step `upto` are left out)."""
    runs = [r for r in runs if upto is None or r["from_step"] < upto]
    parts, prev = [], (False, False)
    for r in runs:
        cur = (r["amp"], r["channels_last"])
        if cur == prev:
            continue
        what = []
        if cur[0] != prev[0]:
            what.append("bfloat16 autocast (`--amp`)" if cur[0] else "float32 again")
        if cur[1] != prev[1]:
            what.append("channels-last weights (`--channels-last`)" if cur[1] else "the default memory layout again")
        parts.append(f"{' and '.join(what)} {since(r['from_step']).lower()}")
        prev = cur
    if not parts:
        return "float32"
    return ", then ".join((["float32"] if not parts[0].endswith("from the start") else []) + parts)


def build_training_section(log_dir, weights_path, meta, window, step_arg, hardware, train_defaults=None):
    train_rows = read_csv_rows(os.path.join(log_dir, TRAIN_CSV)) if log_dir else []
    val_rows = read_csv_rows(os.path.join(log_dir, VAL_CSV)) if log_dir else []
    so = parse_train_stdout(os.path.join(log_dir, TRAIN_STDOUT)) if log_dir else parse_train_stdout(None)
    step, el, how = identify_step(weights_path, meta, log_dir, train_rows, so["saves"], step_arg)
    w = auto_window(train_rows, window)
    bins = window_table(train_rows, w)
    vrows = val_table(val_rows, train_rows)
    args = so["args"] or {}
    warm = int(args.get("warmup", 0) or 0)
    frozen = so["bn_frozen"]
    # the first of these with enough bins: train EPE before and after a batch-norm freeze are
    # not the same measurement (batch statistics vs fixed ones), so the part after it first
    bases = [(warm + 1, "bins after the warm-up"), (1, "all bins including the warm-up, as fewer than 3 follow it")]
    if frozen:
        bases.insert(0, (max(warm, frozen["step"]) + 1, "bins after the batch-norm freeze"))
    fit = None
    for min_step, basis in bases if bins else []:
        fit = fit_power_law(bins, "epe", min_step=min_step)
        if fit is not None:
            fit["basis"] = basis
            break
    tr_d = dedupe_steps(train_rows)
    weights = [max(1, int(r["step"]) - (int(tr_d[i - 1]["step"]) if i else 0)) for i, r in enumerate(tr_d)]
    sps = _wmean(tr_d, "step_s", weights) if tr_d else None
    # the step time of the run as it is now (its last 200 logged steps), for projections
    recent = [i for i, r in enumerate(tr_d) if int(r["step"]) > int(tr_d[-1]["step"]) - 200] if tr_d else []
    recent_sps = _wmean([tr_d[i] for i in recent], "step_s", [weights[i] for i in recent]) if recent else None
    crop = args.get("crop") or [None, None]
    scene_hw = [c + c // 4 for c in crop] if all(isinstance(c, int) for c in crop) else None
    cmd = None
    if args:
        cmd = train_command(args, train_defaults)
    return {
        "snapshot_step": step, "snapshot_hours": (el / 3600.0) if el is not None else None,
        "snapshot_step_source": how,
        "log_last_step": int(tr_d[-1]["step"]) if tr_d else None,
        "log_last_hours": (tr_d[-1]["elapsed_s"] / 3600.0) if tr_d and isinstance(tr_d[-1].get("elapsed_s"), (int, float)) else None,
        "mean_step_s": sps, "recent_step_s": recent_sps,
        "precision": precision_text(so["runs"], step), "window": w, "curve": bins, "val": vrows, "fit": fit,
        "args": sanitize_args(args), "config_logged": so["config"], "starts": so["starts"],
        "command": cmd, "hardware": hardware, "scene_hw": scene_hw,
        "crop_str": f"{crop[0]}x{crop[1]}" if crop[0] else "",
        "bn_frozen": frozen,
        "lr_segments": lr_segments(train_rows, warm),
        "dist_loss": dist_loss_runs(so["runs"], step),
        "antialias_mix": antialias_runs(so["runs"], step),
    }


def option_starts(runs, upto, key):
    """The starts before `upto` at which key(run) differs from the start before (the first
    start is compared with key({})): where a training option changed."""
    out, prev = [], key({})
    for r in runs:
        if upto is not None and r["from_step"] >= upto:
            break
        k = key(r)
        if k != prev:
            out.append(r)
        prev = k
    return out


def dist_loss_runs(runs, upto=None):
    """The starts before `upto` that trained with --dist-loss, and their settings, as
    {"from_step", "weight", "sigma", "stride"} (the loss changes at each)."""
    def key(r):
        w = r.get("dist_loss") or 0.0
        return (w, r.get("dist_sigma"), r.get("dist_stride")) if w else (0.0,)

    return [{"from_step": r["from_step"], "weight": r.get("dist_loss") or 0.0, "sigma": r.get("dist_sigma"),
             "stride": r.get("dist_stride")} for r in option_starts(runs, upto, key)]


def antialias_runs(runs, upto=None):
    """The starts before `upto` where the share of supersampled training scenes
    (train.py --antialias-mix) changed, as {"from_step", "share"}."""
    return [{"from_step": r["from_step"], "share": r.get("antialias_mix") or 0.0}
            for r in option_starts(runs, upto, lambda r: r.get("antialias_mix") or 0.0)]


def main(argv=None):
    p = argparse.ArgumentParser(description="Write the model card (README.md, model_card.json, learning_curve.png) "
                                            "of a StereoDRNet weight file")
    p.add_argument("--weights", required=True, help=".safetensors weight file")
    p.add_argument("--log-dir", default=None, help="the training run's --ckpt-dir (train_log.csv, val_log.csv, train.log)")
    p.add_argument("--out-dir", default=None, help="where to write the card (default: the weight file's folder)")
    p.add_argument("--synth-count", type=int, default=20, help="held-out synthetic test scenes")
    p.add_argument("--synth-size", type=int, nargs=2, default=[256, 512], metavar=("H", "W"))
    p.add_argument("--motorcycle-ndisp", type=int, default=64, help="SGBM disparity range on Motorcycle")
    p.add_argument("--window", type=int, default=100, help="learning-curve bin (steps; enlarged past 30 rows)")
    p.add_argument("--step", type=int, default=None, help="training step of the weight file (else detected)")
    p.add_argument("--hardware", default="1 thread (torch.set_num_threads(1), nice 19) of a 2-core x86-64 "
                                          "(Intel Xeon) cloud VM shared with other jobs, no GPU",
                   help="the training hardware, as written into the card")
    p.add_argument("--threads", type=int, default=1, help="torch/OpenCV CPU threads for the evaluation")
    p.add_argument("--device", default="cpu")
    p.add_argument("--reuse-eval", action="store_true",
                   help="take the accuracy figures from an existing model_card.json made for the same file and settings")
    p.add_argument("--no-eval", action="store_true", help="skip the accuracy evaluation (card without figures)")
    p.add_argument("--reuse-training", action="store_true",
                   help="take the training section (learning curve, history of the run) from an existing model_card.json "
                        "made for the same file, when the run's --log-dir is no longer there")
    a = p.parse_args(argv)

    out_dir = a.out_dir or os.path.dirname(os.path.abspath(a.weights))
    os.makedirs(out_dir, exist_ok=True)
    json_path = os.path.join(out_dir, "model_card.json")
    info = file_info(a.weights)
    cfg = info.get("config") or {}
    maxdisp = int(cfg.get("maxdisp", 96))

    cmd = f"python3 weights-tools/model_card.py --weights {info['file']}" + (" --log-dir DIR" if a.log_dir else "")
    if a.synth_count != 20:
        cmd += f" --synth-count {a.synth_count}"
    if list(a.synth_size) != [256, 512]:
        cmd += f" --synth-size {a.synth_size[0]} {a.synth_size[1]}"
    cmd += f" --threads {a.threads}"

    # the training section first: it may compare the file with the live checkpoint
    t0 = time.time()
    old_card = None
    if os.path.exists(json_path):
        with open(json_path) as f:
            old_card = json.load(f)
    same_file = bool(old_card) and old_card.get("weights", {}).get("sha256") == info["sha256"]
    if a.reuse_training:
        if not (same_file and old_card.get("training")):
            p.error(f"--reuse-training: {json_path} is missing or was made for another file")
        training = old_card["training"]
        cmd = old_card["command"].split(" --threads")[0] + f" --threads {a.threads}"
        print("reusing the training section of the existing model_card.json", flush=True)
    else:
        training = build_training_section(a.log_dir, a.weights, info["metadata"], a.window, a.step, a.hardware)
    print(f"training log: snapshot step {training['snapshot_step']} ({training['snapshot_step_source']}), "
          f"log to step {training['log_last_step']}, {len(training['curve'])} bins, {len(training['val'])} val rows",
          flush=True)

    settings = {"synth_count": a.synth_count, "synth_hw": list(a.synth_size), "maxdisp": maxdisp,
                "motorcycle_ndisp": a.motorcycle_ndisp}
    results, secs = None, None
    if a.reuse_eval and same_file:
        oe = old_card.get("evaluation", {})
        if all(oe.get(k) == v for k, v in settings.items()):
            results, secs = oe.get("results"), oe.get("seconds")
            print("reusing the accuracy figures of the existing model_card.json", flush=True)
    if results is None and not a.no_eval:
        if a.threads > 0:
            import cv2
            import torch

            torch.set_num_threads(a.threads)
            cv2.setNumThreads(a.threads)
        print(f"evaluating {info['file']} and SGBM on {a.synth_count} synthetic scenes and Motorcycle ...", flush=True)
        results, secs = run_evaluation(a.weights, a.synth_count, a.synth_size, maxdisp, a.device, a.motorcycle_ndisp)
        print(f"evaluation took {secs:.0f} s", flush=True)
    card = {
        "generated_by": "weights-tools/model_card.py", "command": cmd, "weights": info,
        "evaluation": {**settings, "threads": a.threads, "seconds": secs, "results": results or {},
                       "methods": {"StereoDRNet": "refined left disparity of the weight file (PyTorch reference, f32)",
                                   "SGBM": "OpenCV StereoSGBM as in evaluate.sgbm(), holes filled"}},
        "training": training,
    }
    png = os.path.join(out_dir, "learning_curve.png")
    sg_m = (results or {}).get("SGBM", {}).get("motorcycle", {}).get("epe")
    card["plot"] = bool(training["curve"]) and make_plot(training["curve"], training["val"], png,
                                                         training["snapshot_step"], sg_m,
                                                         (training.get("bn_frozen") or {}).get("step"))
    if not card["plot"]:
        print("learning-curve plot skipped (no log or no matplotlib)", flush=True)
    card["history"] = update_history(json_path, card)
    card["verdict"] = verdict(card)
    with open(json_path, "w") as f:
        json.dump(card, f, indent=1, sort_keys=False)
        f.write("\n")
    with open(os.path.join(out_dir, "README.md"), "w") as f:
        f.write(render_card(card))
    if results:
        print(accuracy_table(results))
    print(f"wrote {os.path.join(out_dir, 'README.md')}, {json_path}" + (f", {png}" if card["plot"] else "")
          + f" in {time.time() - t0:.0f} s", flush=True)
    return card


if __name__ == "__main__":
    main()
