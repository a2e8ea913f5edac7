"""A training run's logs, as train.py writes them into its ``--ckpt-dir``: ``train_log.csv``
(one row per ``--log-every`` steps, each the mean over those steps), ``val_log.csv`` and
``train.log`` (its stdout: the config, arguments, checkpoint saves and batch-norm freeze of
every start). ``build_training_section`` turns them into the model card's training section:
the binned learning curve, a power-law fit, the recipe and the command line of the run, and
the training step of the weight file (``identify_step``).
"""
from __future__ import annotations

import csv
import json
import math
import os
import re
import time

import numpy as np

TRAIN_CSV, VAL_CSV, TRAIN_STDOUT = "train_log.csv", "val_log.csv", "train.log"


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
        from .training import parse_args

        defaults = vars(parse_args(["--ckpt-dir", "x"]))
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
            parts.append(flag + " " + " ".join(fmt_arg(x) for x in v))
        else:
            parts.append(f"{flag} {fmt_arg(v)}")
    return " ".join(parts)


def fmt_arg(v):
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


def since(step):
    """'From the start' or 'From step N': when a training option took effect."""
    return "From the start" if step == 0 else f"From step {step}"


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
