"""The model card of a StereoDRNet weight file (weights/README.md and model_card.json): the
evaluation it runs (``run_evaluation``), its tables, and the text, whose prose is in
``card_template.md`` (``fill`` puts the figures into its fragments). The command line is
``python3 weights-tools/model_card.py``.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import re
import string
import time

import numpy as np

from . import REPO
from .runlog import fmt_arg, law_at, since, steps_to

HERE = os.path.dirname(os.path.abspath(__file__))

# The paper-style reference budgets quoted in the verdict.
PSMNET_SAMPLES = 10 * 35_454  # PSMNet: 10 SceneFlow epochs (35,454 training pairs), batch 12, 256x512 crops


def file_info(path):
    from safetensors import safe_open

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    with safe_open(path, framework="pt") as f:
        meta = dict(sorted((f.metadata() or {}).items()))  # safetensors returns hash-map order
        n = sum(int(np.prod(f.get_slice(k).get_shape())) for k in f.keys())
    return {"file": display_path(path), "bytes": os.path.getsize(path), "sha256": h.hexdigest(),
            "metadata": meta, "config": json.loads(meta["config"]) if "config" in meta else None,
            "tensor_elements": n}


def display_path(path):
    ap = os.path.abspath(path)
    if ap.startswith(REPO + os.sep):
        return os.path.relpath(ap, REPO)
    return os.path.basename(ap)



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
# the engine's automatic scale (`--scale auto`), the default of `drnet-wgpu infer` and `eval`
AUTO = "StereoDRNet auto"
METHOD_LABELS = {AUTO: "**this file, no flags** (`--scale auto`)", "StereoDRNet": "this file, `--scale 1`", WINDOWED: f"this file, `--mode-window {MODE_WINDOW}`",
                 FILTERED: f"this file, `--mode-window {MODE_WINDOW} --median {MEDIAN}`",
                 POLISHED: f"this file, `{POLISHED_FLAGS}`",
                 SCALED: f"this file, `--scale {SCALE:g}`",
                 SCALED_WINDOWED: f"this file, `--scale {SCALE:g} --mode-window {MODE_WINDOW}`",
                 "SGBM": "OpenCV SGBM"}


def run_evaluation(weights, synth_count, synth_hw, maxdisp, device="cpu", motorcycle_ndisp=64, only=None):
    """evaluate() of the card's methods (those named in `only`, when given) -> (results, seconds)."""
    from . import evaluation as ev

    cfg, model = ev.load_network(weights=weights, device=device)
    methods = {
        AUTO: ev.NetworkMethod(model, device, scale="auto"),
        "StereoDRNet": ev.NetworkMethod(model, device),
        WINDOWED: ev.NetworkMethod(model, device, mode_window=MODE_WINDOW),
        FILTERED: ev.NetworkMethod(model, device, mode_window=MODE_WINDOW, median=MEDIAN),
        POLISHED: ev.NetworkMethod(model, device, mode_window=MODE_WINDOW, median=MEDIAN, subpixel=True),
        SCALED: ev.NetworkMethod(model, device, scale=SCALE),
        SCALED_WINDOWED: ev.NetworkMethod(model, device, mode_window=MODE_WINDOW, scale=SCALE),
        **{f"StereoDRNet x{sc:g}": ev.NetworkMethod(model, device, scale=sc) for sc in SCALE_SWEEP},
        "SGBM": lambda l, r, md: ev.sgbm(l, r, md),
    }
    if only is not None:
        methods = {k: v for k, v in methods.items() if k in only}
    t = time.time()
    res = ev.evaluate(methods, synth_count, tuple(synth_hw), maxdisp, True, motorcycle_ndisp)
    if AUTO in methods:
        c = methods[AUTO].chosen  # in evaluate()'s order: the synthetic scenes, Motorcycle, Aloe
        trials = methods[AUTO].trials
        res.setdefault(AUTO, {})["chosen_scales"] = {"synth": c[:synth_count], "motorcycle": c[synth_count],
                                                    "aloe": c[synth_count + 1]}
        res[AUTO]["trials"] = {"motorcycle": trials[synth_count], "aloe": trials[synth_count + 1]}
    return res, time.time() - t


def card_methods():
    """The names of every method run_evaluation() scores."""
    return [AUTO, "StereoDRNet", WINDOWED, FILTERED, POLISHED, SCALED, SCALED_WINDOWED,
            *(f"StereoDRNet x{sc:g}" for sc in SCALE_SWEEP), "SGBM"]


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
    rows = [(f"`--scale {sc:g}`", res.get("StereoDRNet" if sc == 1.0 else f"StereoDRNet x{sc:g}", {}))
            for sc in scales] + [("OpenCV SGBM", res.get("SGBM", {}))]
    if res.get(AUTO, {}).get("motorcycle"):
        rows.insert(0, ("no flags (`--scale auto`: " + auto_choice_text(res) + ")", res[AUTO]))
    if not all(r.get("motorcycle") for _, r in rows):
        return ""
    lines = ["| network alone | Motorcycle EPE (px) | Motorcycle bad-3 (%) | Aloe EPE (px) | Aloe bad-3 (%) |",
             "|---|---|---|---|---|"]
    for label, r in rows:
        m, a = r.get("motorcycle", {}), r.get("aloe", {})
        lines.append(f"| {label} | {_f(m.get('epe'), '{:.3f}')} | {_f(m.get('bad3'))} | {_f(a.get('epe'), '{:.3f}')} | "
                     f"{_f(a.get('bad3'))} |")
    return "\n".join(lines)


def auto_trials_text(res, pair):
    """The automatic scale's trials on a real pair, e.g. "1.54 px at scale 1, 1.64 px at 1.5"."""
    t = (res.get(AUTO, {}).get("trials") or {}).get(pair) or []
    return ", ".join(f"{lr:.2f} px at " + ("scale " if i == 0 else "") + f"{s:g}" for i, (s, lr) in enumerate(t)) or "-"


def auto_misses_text(res):
    """Where the automatic scale kept the scale whose answer is the worse one on a real pair."""
    out = []
    chosen = res.get(AUTO, {}).get("chosen_scales") or {}
    for pair in ("motorcycle", "aloe"):
        at = {1.0: res.get("StereoDRNet", {}).get(pair), SCALE: res.get(SCALED, {}).get(pair)}
        kept = chosen.get(pair)
        other = SCALE if kept == 1.0 else 1.0
        if kept in at and at[kept] and at[other] and at[other]["epe"] < at[kept]["epe"]:
            out.append(f" On {pair.capitalize()} the criterion kept scale {kept:g}, whose answer is the worse one "
                       f"({at[kept]['epe']:.2f} px against {at[other]['epe']:.2f} at {other:g}): an answer that is wrong "
                       "in both views alike is consistent, the miss this criterion can make.")
    return "".join(out)


def auto_choice_text(res):
    """Which scale the automatic choice kept on each real pair, e.g. "1.5 on Motorcycle, 1 on Aloe"."""
    chosen = res.get(AUTO, {}).get("chosen_scales") or {}
    return ", ".join(f"{chosen[k]:g} on {k.capitalize()}" for k in ("motorcycle", "aloe") if k in chosen) or "?"


REGIONS = (("occluded", "occluded in the left view"), ("edges", "non-occluded, within 3 px of a disparity edge"),
           ("interior", "non-occluded, the rest"))


def region_table(res):
    """Motorcycle by kind of pixel (metrics.region_metrics): each method's EPE, bad-3 and the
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
    (metrics.plane_phase_metrics): each method's EPE there and where its predictions fall."""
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


def _share(chosen):
    """The share (%) of the choices that kept a scale over 1."""
    return 100.0 * sum(s > 1 for s in chosen) / len(chosen) if chosen else None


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
    ma, maa, alsg = row(AUTO), res.get(AUTO, {}).get("aloe"), res.get("SGBM", {}).get("aloe")
    auto = ""
    if ma and maa and alsg:
        auto = fill("summary_auto", epe=ma["epe"], bad3=ma["bad3"], sgbm_epe=msg["epe"], sgbm_bad3=msg["bad3"],
                    aloe_epe=maa["epe"], aloe_bad3=maa["bad3"], aloe_sgbm_epe=alsg["epe"], aloe_sgbm_bad3=alsg["bad3"],
                    moto_beats=_beats_word(_beats(ma, msg)), aloe_beats=_beats_word(_beats(maa, alsg)),
                    chosen=auto_choice_text(res)) + "\n"
    return auto + fill(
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
        lr = fill("lr_schedule", lr=fmt_arg(args.get("lr", "?")), warmup=args.get("warmup", "?"),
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
        "auto_note": fill_if(res.get(AUTO), "auto_note", maxdisp=maxdisp,
                             synth_share=_share((res.get(AUTO, {}).get("chosen_scales") or {}).get("synth"))),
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
    ma, maa = res.get(AUTO, {}).get("motorcycle"), res.get(AUTO, {}).get("aloe")
    asg = res.get("SGBM", {}).get("aloe")
    auto_beats = bool(ma and maa and asg) and _beats(ma, msg) and _beats(maa, asg)
    beats = _beats(mdr, msg)
    ms = res.get(SCALED, {}).get("motorcycle")
    beats_scaled = bool(ms) and _beats(ms, msg)
    step = tr.get("snapshot_step")
    batch = (tr.get("args") or {}).get("batch", "?")
    status = "reached" if beats else (f"reached with `--scale {SCALE:g}`" if beats_scaled else "not reached")
    out = []
    if ma and maa and asg:
        sa = res.get(AUTO, {}).get("synth_all") or {}
        out.append(fill("verdict_auto", status="reached" if auto_beats else "not reached", epe=ma["epe"], bad3=ma["bad3"],
                        sgbm_epe=msg["epe"], sgbm_bad3=msg["bad3"], aloe_epe=maa["epe"], aloe_bad3=maa["bad3"],
                        aloe_sgbm_epe=asg["epe"], aloe_sgbm_bad3=asg["bad3"], chosen=auto_choice_text(res),
                        moto_trials=auto_trials_text(res, "motorcycle"), aloe_trials=auto_trials_text(res, "aloe"),
                        misses=auto_misses_text(res),
                        synth_epe=sa.get("epe"), synth_bad3=sa.get("bad3"), one_epe=(sdr or {}).get("epe"),
                        one_bad3=(sdr or {}).get("bad3")))
    out += [fill("verdict_target", status=status, epe=mdr["epe"], bad3=mdr["bad3"], sgbm_epe=msg["epe"],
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


# ----------------------------------------------------------------------------- the files

METHODS = {"StereoDRNet": "refined left disparity of the weight file (PyTorch reference, f32)",
           "SGBM": "OpenCV StereoSGBM as in evaluation.sgbm(), holes filled"}


def write_card(out_dir, command, info, settings, threads, results, seconds, training):
    """Writes README.md, model_card.json and (with a learning curve and matplotlib)
    learning_curve.png into out_dir, keeping the history of an earlier model_card.json there;
    returns the card (the JSON's contents)."""
    json_path = os.path.join(out_dir, "model_card.json")
    card = {
        "generated_by": "weights-tools/model_card.py", "command": command, "weights": info,
        "evaluation": {**settings, "threads": threads, "seconds": seconds, "results": results or {},
                       "methods": METHODS},
        "training": training,
    }
    sg_m = (results or {}).get("SGBM", {}).get("motorcycle", {}).get("epe")
    card["plot"] = bool(training["curve"]) and make_plot(training["curve"], training["val"],
                                                         os.path.join(out_dir, "learning_curve.png"),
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
    return card
