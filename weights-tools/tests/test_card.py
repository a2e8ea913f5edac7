"""The model card: reading a run's logs (drnet_tools/runlog.py: parsing, binning, the fit, the
train command) and the card itself (drnet_tools/card.py and card_template.md) on a tiny fake
run (no model is run), and the committed card regenerated from its own model_card.json."""
import json
import os
import shutil

import pytest

import model_card as model_card_script
from drnet_tools import REPO, runlog
from drnet_tools import card as cardlib


ARGS = {"ckpt_dir": "/some/where/run", "data": "synth", "data_root": None, "maxdisp": 96,
        "feature_blocks": [3, 15, 6], "no_refinement": False, "crop": [192, 320], "batch": 1, "lr": 0.001,
        "lr_milestones": [], "lr_gamma": 0.5, "warmup": 20, "clip_grad": 10.0, "steps": 1000000,
        "log_every": 10, "val_every": 50, "val_count": 8, "save_every_min": 10.0, "keep_every": 1000,
        "init_weights": None, "threads": 1, "device": "cpu", "amp": False, "seed": 0, "export": None,
        "half": False}
DEFAULTS = dict(ARGS, maxdisp=192, crop=[256, 512], warmup=200, clip_grad=0.0, val_every=500,
                keep_every=2000, threads=0)


def _fake_run(d, steps=250, resume_at=None):
    """train_log.csv (every 10 steps, plus step 1), val_log.csv, train.log like train.py writes."""
    fields = ["step", "time", "elapsed_s", "lr", "loss", "disp1", "disp2", "disp3", "refined", "occlusion",
              "epe", "bad3", "step_s"]
    rows = []
    logged = [1] + list(range(10, steps + 1, 10))
    for s in logged:
        epe = 40.0 / s ** 0.5
        rows.append([s, f"2026-01-01 00:{s // 10 // 60:02d}:{s // 10 % 60:02d}", 10.0 * s, 0.001, 2 * epe,
                     epe, epe, epe, epe, 0.5, epe, 90.0 - s / 10, 10.0])
    if resume_at:  # a resumed run logs the steps after its checkpoint again
        for r in list(rows):
            if r[0] > resume_at:
                r2 = list(r)
                r2[4] = 999.0
                rows.append(r2)
    with open(os.path.join(d, "train_log.csv"), "w") as f:
        f.write(",".join(fields) + "\n")
        for r in rows:
            f.write(",".join(str(x) for x in r) + "\n")
    with open(os.path.join(d, "val_log.csv"), "w") as f:
        f.write("step,time,all_epe,all_bad1,all_bad2,all_bad3,all_d1,noc_epe,noc_bad1,noc_bad2,noc_bad3,noc_d1,"
                "d3_epe,occ_acc\n")
        for s in range(50, steps + 1, 50):
            f.write(f"{s},2026-01-01 00:00:00,{30 / s ** 0.5:.4f},90,80,70,65,1,2,3,4,5,6,77\n")
    cfg = {"maxdisp": 96, "refinement": True, "feature_blocks": [3, 15, 6]}
    with open(os.path.join(d, "train.log"), "w") as f:
        f.write(f"config {json.dumps(cfg)}; 5.09 M parameters; device cpu; threads 1\n")
        f.write(f"args {json.dumps(ARGS)}\n")
        f.write("step 1 loss 81.4757 epe 34.449\n")
        f.write("saved /some/where/run/ckpt_latest.pt at step 66\n")
        f.write("saved /some/where/run/ckpt_latest.pt at step 128\n")
        if resume_at:
            f.write(f"resuming from /some/where/run/ckpt_latest.pt at step {resume_at}\n")
            f.write(f"config {json.dumps(cfg)}; 5.09 M parameters; device cpu; threads 1\n")
            f.write(f"args {json.dumps(ARGS)}\n")


def test_parse_and_window(tmp_path):
    _fake_run(str(tmp_path), 250)
    rows = runlog.read_csv_rows(str(tmp_path / "train_log.csv"))
    assert rows[0]["step"] == 1 and isinstance(rows[0]["step"], int) and rows[0]["time"].startswith("2026")
    bins = runlog.window_table(rows, 100)
    assert [b["step"] for b in bins] == [100, 200, 250]
    assert [b["steps"] for b in bins] == [100, 100, 50]  # each row covers the steps since the previous
    # step-weighted mean: step 1 covers 1 step, step 10 covers 9, ...
    r = [x for x in rows if x["step"] <= 100]
    w = [1, 9] + [10] * 9
    assert bins[0]["epe"] == pytest.approx(sum(x["epe"] * wi for x, wi in zip(r, w)) / 100)
    assert bins[1]["hours"] == pytest.approx(2000 / 3600)
    assert bins[2]["bad3"] == pytest.approx(sum(90 - s / 10 for s in range(210, 251, 10)) / 5)
    so = runlog.parse_train_stdout(str(tmp_path / "train.log"))
    assert so["config"]["maxdisp"] == 96 and so["args"]["crop"] == [192, 320]
    assert so["saves"] == [66, 128] and so["starts"] == 1
    v = runlog.val_table(runlog.read_csv_rows(str(tmp_path / "val_log.csv")), rows)
    assert [x["step"] for x in v] == [50, 100, 150, 200, 250]
    assert v[0]["hours"] == pytest.approx(500 / 3600)


def test_resume_dedupes_and_missing_logs(tmp_path):
    _fake_run(str(tmp_path), 200, resume_at=128)
    rows = runlog.read_csv_rows(str(tmp_path / "train_log.csv"))
    d = runlog.dedupe_steps(rows)
    assert [r["step"] for r in d] == sorted({r["step"] for r in rows})
    assert all(r["loss"] == 999.0 for r in d if r["step"] > 128)  # the later log wins
    assert runlog.parse_train_stdout(str(tmp_path / "train.log"))["starts"] == 2
    assert runlog.read_csv_rows(str(tmp_path / "nope.csv")) == []
    assert runlog.parse_train_stdout(None)["args"] is None
    assert runlog.window_table([], 100) == []


def test_precision_of_each_start_is_read(tmp_path):
    _fake_run(str(tmp_path), 200, resume_at=128)
    so = runlog.parse_train_stdout(str(tmp_path / "train.log"))
    assert [{k: r[k] for k in ("from_step", "amp", "channels_last")} for r in so["runs"]] == [
        {"from_step": 0, "amp": False, "channels_last": False}, {"from_step": 128, "amp": False, "channels_last": False}]
    assert all(r["dist_loss"] == 0.0 for r in so["runs"])
    assert runlog.precision_text(so["runs"]) == "float32"
    with open(tmp_path / "train.log", "a") as f:
        f.write("resuming from /some/where/run/ckpt_latest.pt at step 150\n")
        f.write(f"args {json.dumps(dict(ARGS, amp=True))}\n")
        f.write("resuming from /some/where/run/ckpt_latest.pt at step 170\n")
        f.write(f"args {json.dumps(dict(ARGS, amp=True, channels_last=True))}\n")
    runs = runlog.parse_train_stdout(str(tmp_path / "train.log"))["runs"]
    assert [r["from_step"] for r in runs] == [0, 128, 150, 170]
    assert runlog.precision_text(runs) == ("float32, then bfloat16 autocast (`--amp`) from step 150, then "
                                       "channels-last weights (`--channels-last`) from step 170")
    assert runlog.precision_text(runs, upto=160) == "float32, then bfloat16 autocast (`--amp`) from step 150"
    assert runlog.precision_text(runs, upto=100) == "float32"


def test_auto_window_and_fit():
    rows = [{"step": s} for s in range(10, 100_001, 10)]
    w = runlog.auto_window(rows, 100)
    assert 100_000 / w <= 30
    bins = [{"step": s, "epe": 50.0 * s ** -0.5} for s in (200, 400, 800, 1600)]
    fit = runlog.fit_power_law(bins, "epe", min_step=100)
    assert fit["b"] == pytest.approx(0.5) and fit["a"] == pytest.approx(50.0) and fit["r2"] == pytest.approx(1.0)
    assert runlog.steps_to(fit, 0.5) == pytest.approx(10_000)
    assert runlog.fit_power_law(bins[:2], "epe") is None
    flat = runlog.fit_power_law([{"step": s, "epe": 5.0} for s in (1, 2, 3)], "epe")
    assert runlog.steps_to(flat, 1.0) is None


def test_train_command_hides_paths():
    cmd = runlog.train_command(ARGS, DEFAULTS)
    assert cmd.startswith("python3 weights-tools/train.py --ckpt-dir DIR ")
    for part in ("--maxdisp 96", "--feature-blocks 3 15 6", "--crop 192 320", "--batch 1", "--lr 0.001",
                 "--warmup 20", "--clip-grad 10", "--val-every 50", "--keep-every 1000", "--threads 1"):
        assert part in cmd
    assert "/some" not in cmd and "--amp" not in cmd and "--lr-milestones" not in cmd
    assert runlog.train_command(dict(ARGS, amp=True, lr_milestones=[5000, 8000]), DEFAULTS).count("--amp") == 1
    assert "--lr-milestones 5000 8000" in runlog.train_command(dict(ARGS, lr_milestones=[5000, 8000]), DEFAULTS)
    assert "--init-weights PATH" in runlog.train_command(dict(ARGS, init_weights="/x/w.safetensors"), DEFAULTS)
    s = runlog.sanitize_args(dict(ARGS, export="/x/y.safetensors"))
    assert s["ckpt_dir"] == "DIR" and s["export"] == "PATH"


def test_render_card_without_model(tmp_path):
    _fake_run(str(tmp_path), 250)
    tr = runlog.build_training_section(str(tmp_path), __file__, {"train_step": "200"}, 100, None, "a test box",
                                   DEFAULTS)
    assert tr["snapshot_step"] == 200 and tr["snapshot_hours"] == pytest.approx(2000 / 3600)
    assert tr["log_last_step"] == 250 and tr["mean_step_s"] == pytest.approx(10.0)
    assert tr["fit"] is not None and tr["fit"]["b"] > 0
    m = {"epe": 1.0, "bad1": 10.0, "bad2": 5.0, "bad3": 3.0, "d1": 2.0, "n": 100}
    res = {"StereoDRNet": {"synth_all": m, "synth_noc": m, "motorcycle": dict(m, epe=5.0, bad3=40.0, seconds=1.0)},
           "SGBM": {"synth_all": m, "synth_noc": m, "motorcycle": dict(m, epe=1.5, bad3=8.0, seconds=0.1),
                    "synth_density_before_fill": 90.0, "motorcycle_density_before_fill": 85.0}}
    res[cardlib.WINDOWED] = {"synth_all": m, "synth_noc": m, "motorcycle": dict(m, epe=4.5, bad3=30.0, seconds=1.0)}
    res[cardlib.FILTERED] = {"synth_all": m, "synth_noc": m, "motorcycle": dict(m, epe=4.25, bad3=29.0, seconds=1.0)}
    res[cardlib.POLISHED] = {"synth_all": m, "synth_noc": m, "motorcycle": dict(m, epe=1.4, bad3=7.5, seconds=1.0)}
    regions = {"occluded": dict(m, epe=20.0, n=10), "edges": dict(m, epe=4.0, n=30), "interior": dict(m, n=60)}
    for name in res:
        res[name]["motorcycle_regions"] = regions
        res[name]["motorcycle_plane_phase"] = [{"lo": lo, "hi": lo + 0.5, "epe": 0.5 + lo, "gt_share": 25.0,
                                                "pred_share": 40.0 - 10 * lo} for lo in (0.0, 0.5, 1.0, 1.5)]
    res["StereoDRNet"]["motorcycle_heads"] = {k: dict(m, epe=e) for k, e in
                                              (("disp1", 6.0), ("disp2", 5.5), ("disp3", 5.2), ("disp_refined", 5.0))}
    card = {"command": "python3 weights-tools/model_card.py --weights w --log-dir DIR",
            "weights": {"file": "weights/x.safetensors", "bytes": 10, "sha256": "0" * 64,
                        "metadata": {"dtype": "f16"}, "config": {"maxdisp": 96}, "tensor_elements": 5},
            "evaluation": {"synth_count": 2, "synth_hw": [64, 128], "maxdisp": 96, "motorcycle_ndisp": 64,
                           "threads": 1, "results": res},
            "training": tr, "plot": False}
    card["verdict"] = cardlib.verdict(card)
    assert "not reached" in card["verdict"][0]
    assert "EPE 1.40 px and bad-3 7.5 % on Motorcycle: it beats SGBM on both" in card["verdict"][1]
    assert "The network alone at scale 1 does not." in card["verdict"][1]
    assert not any("Snapshots of the same run after this one" in v for v in card["verdict"])
    # a later snapshot that measured worse on both sets: the verdict says so against the fit
    later = {"sha256": "1" * 64, "step": 400, "hours": 1.0, "motorcycle": {"epe": 5.5, "bad3": 41.0, "d1": 41.0},
             "synth_all": {"epe": 1.5, "bad3": 3.0, "d1": 2.0}}
    card["history"] = [later]
    text = " ".join(cardlib.verdict(card))
    b = tr["fit"]["b"]
    assert f"step 400: 5.50 px measured, {5.0 * 2 ** -b:.2f} predicted" in text, text
    assert "None is better than this file on Motorcycle or on the synthetic test set" in text
    card["history"] = [dict(later, motorcycle={"epe": 4.9, "bad3": 39.0, "d1": 39.0})]
    text = " ".join(cardlib.verdict(card))
    assert "step 400: 4.90 px measured" in text and "None is better" not in text
    card["history"] = [dict(later, step=100)]
    assert "Snapshots of the same run after this one" not in " ".join(cardlib.verdict(card))
    del card["history"]
    assert tr["dist_loss"] == []
    tr["dist_loss"] = [{"from_step": 100, "weight": 0.5, "sigma": 1.5, "stride": 2}]
    assert tr["antialias_mix"] == []
    tr["antialias_mix"] = [{"from_step": 200, "share": 0.5}]
    md = cardlib.render_card(card)
    assert "From step 100, not in the paper: + 0.5 x (0.2 CE1 + 0.4 CE2 + 0.6 CE3)" in md
    assert "From step 200, 50 % of the training scenes were drawn with 2x2 supersampling" in md
    for s in ("| Motorcycle (All finite GT) | this file, `--scale 1` | 5.000 |", "| 250 | 0.69 |", "--ckpt-dir DIR",
              "--ckpt-dir NEWDIR", "--init-weights weights/drnet-default.safetensors", "does not beat SGBM",
              "| occluded in the left view | 10.0 % | this file, `--scale 1` | 20.000 | 3.00 | 2.000 |",
              "| 1.5-2.0 | 25.0 % | 2.000 | 25.0 % | 2.000 | 25.0 % |", "pixel locking",
              "| d3, after the third | 5.200 |", "| refined (the output) | 5.000 |",
              "| Motorcycle (All finite GT) | this file, `--mode-window 4` | 4.500 |", "sub-pixel MAP",
              "Motorcycle gives EPE 4.50 px and bad-3 30.0 %",
              "| Motorcycle (All finite GT) | this file, `--mode-window 4 --median 10` | 4.250 |",
              "`--mode-window 4 --median 10`) gives EPE 4.25 px and bad-3 29.0 %", "not a held-out choice",
              "| Motorcycle (All finite GT) | this file, `--mode-window 4 --subpixel --median 10` | 1.400 |",
              "(`--mode-window 4 --subpixel --median 10`) it gives EPE 1.40 px and bad-3 7.5 %", "9 x 9 window"):
        assert s in md, s
    assert "/some/where" not in md and "/some/where" not in json.dumps(card)
    assert "## " in md and "The network alone at the scales" not in md  # no scale rows, no scale table


def test_card_with_the_network_at_a_scale_and_aloe(tmp_path):
    """The --scale rows: the status counts the network alone at the card's scale, the verdict
    says how the scale was found and what it gives on Aloe, the scale table has both pairs."""
    m = {"epe": 1.0, "bad1": 10.0, "bad2": 5.0, "bad3": 3.0, "d1": 2.0, "n": 100}
    real = lambda e, b: {"motorcycle": dict(m, epe=e, bad3=b), "aloe": dict(m, epe=e - 0.1, bad3=b - 1)}
    res = {"StereoDRNet": {"synth_all": m, "synth_noc": m, **real(1.7, 9.7)},
           "SGBM": {"synth_all": m, "synth_noc": m, **real(1.55, 8.7)},
           cardlib.SCALED: real(1.28, 7.2), cardlib.SCALED_WINDOWED: real(1.27, 6.5),
           **{f"StereoDRNet x{sc:g}": real(1.5 - sc / 10, 8.5) for sc in cardlib.SCALE_SWEEP}}
    card = {"command": "c", "weights": {"file": "weights/x.safetensors", "bytes": 10, "sha256": "0" * 64,
                                        "metadata": {"dtype": "f16"}, "config": {"maxdisp": 96}, "tensor_elements": 5},
            "evaluation": {"synth_count": 2, "synth_hw": [64, 128], "maxdisp": 96, "motorcycle_ndisp": 64,
                           "threads": 1, "results": res},
            "training": {"snapshot_step": 100, "curve": [], "val": []}, "plot": False}
    v = cardlib.verdict(card)
    assert "Status: reached with `--scale 1.5`.**" in v[0], v[0]
    assert "at `--scale 1.5`: EPE 1.28 px, bad-3 7.2 %" in v[0]
    assert "1.18 px / 6.2 % there (default scale 1.60 / 8.7; SGBM 1.45 / 7.7), so it beats SGBM" in v[1], v[1]
    assert not any("This is expected at step" in x for x in v)
    table = cardlib.scale_table(res)
    assert "| `--scale 1` | 1.700 | 9.70 | 1.600 | 8.70 |" in table, table
    assert "| `--scale 1.5` | 1.280 | 7.20 | 1.180 | 6.20 |" in table
    assert "| OpenCV SGBM | 1.550 | 8.70 | 1.450 | 7.70 |" in table
    # a scale that does not beat SGBM: not reached
    res[cardlib.SCALED] = real(1.6, 9.0)
    assert "Status: not reached.**" in cardlib.verdict(card)[0]
    card["verdict"] = v
    md = cardlib.render_card(card)
    assert "| Aloe, third size (All finite GT) | this file, `--scale 1.5` |" in md
    assert "The network alone at the scales the card ran" in md


def test_batch_norm_freeze_is_read_and_fitted_after(tmp_path):
    _fake_run(str(tmp_path), 600)
    with open(tmp_path / "train.log", "a") as f:
        f.write("step 300: batch norms frozen, statistics averaged over 100 batches (284s)\n")
    so = runlog.parse_train_stdout(str(tmp_path / "train.log"))
    assert so["bn_frozen"] == {"step": 300, "batches": 100}
    tr = runlog.build_training_section(str(tmp_path), __file__, {"train_step": "600"}, 100, None, "a test box",
                                   DEFAULTS)
    assert tr["bn_frozen"]["step"] == 300
    assert tr["fit"]["basis"] == "bins after the batch-norm freeze" and tr["fit"]["from_step"] > 300
    m = {"epe": 1.0, "bad1": 10.0, "bad2": 5.0, "bad3": 3.0, "d1": 2.0, "n": 100}
    card = {"command": "c", "weights": {"file": "w", "bytes": 1, "sha256": "0" * 64, "metadata": {},
                                        "config": {"maxdisp": 96}, "tensor_elements": 1},
            "evaluation": {"synth_count": 0, "synth_hw": [64, 128], "maxdisp": 96, "motorcycle_ndisp": 64,
                           "threads": 1, "results": {"StereoDRNet": {"motorcycle": m}, "SGBM": {"motorcycle": m}}},
            "training": tr, "plot": False}
    card["verdict"] = cardlib.verdict(card)
    assert "then frozen (`--freeze-bn-at`)" in cardlib.render_card(card)


def test_antialias_starts_are_read():
    runs = [{"from_step": 0, "antialias_mix": 0.0}, {"from_step": 900, "antialias_mix": 0.5},
            {"from_step": 1200, "antialias_mix": 0.5}, {"from_step": 3000}]
    assert runlog.antialias_runs(runs, 2000) == [{"from_step": 900, "share": 0.5}]
    assert runlog.antialias_runs(runs) == [{"from_step": 900, "share": 0.5}, {"from_step": 3000, "share": 0.0}]


def test_dist_loss_starts_are_read():
    runs = [{"from_step": 0, "dist_loss": 0.0}, {"from_step": 500, "dist_loss": 0.0},
            {"from_step": 900, "dist_loss": 0.5, "dist_sigma": 1.5, "dist_stride": 2},
            {"from_step": 1200, "dist_loss": 0.5, "dist_sigma": 1.5, "dist_stride": 2},
            {"from_step": 3000, "dist_loss": 0.0}]
    assert runlog.dist_loss_runs(runs, 2000) == [{"from_step": 900, "weight": 0.5, "sigma": 1.5, "stride": 2}]
    assert len(runlog.dist_loss_runs(runs)) == 2 and runlog.dist_loss_runs(runs)[1]["weight"] == 0.0
    assert runlog.dist_loss_runs(runs[:2]) == []


def test_lr_segments_follow_the_log():
    rows = [{"step": s, "lr": 1e-3 * min(1.0, s / 20)} for s in (1, 10, 20)]
    rows += [{"step": s, "lr": 1e-3} for s in (30, 40)] + [{"step": s, "lr": 5e-4} for s in (50, 60)]
    rows += [{"step": 60, "lr": 2.5e-4}]  # a resumed run logs step 60 again: the later row wins
    segs = runlog.lr_segments(rows, warmup=20)
    assert segs == [{"from": 1, "to": 20, "lr": None}, {"from": 21, "to": 40, "lr": 1e-3},
                    {"from": 41, "to": 50, "lr": 5e-4}, {"from": 51, "to": 60, "lr": 2.5e-4}]


def test_template_fragments_and_fill():
    frags = cardlib.fragments()
    assert {"card", "summary", "verdict_target", "regions"} <= set(frags)
    assert frags["summary_windowed"].startswith("\n")  # a fragment keeps its leading blank line
    assert "<!--" not in "".join(frags.values())
    # a missing figure prints as '-'; a line that is only an empty block disappears
    assert cardlib.fill("timing", threads=2, thread_word="threads", network_s=None, sgbm_s=float("nan")) == \
        "* Time on Motorcycle on the evaluating machine (2 CPU threads): network - s, SGBM - s."
    kept = cardlib.fill("summary", snapshot="A", step=1, hours=None, epe=1.0, bad3=2.0, sgbm_epe=3.0,
                        sgbm_bad3=4.0, beats="beats", target="(t)", windowed="", filtered="", polished="", scaled="")
    assert kept == "A (step 1, - h of training on the CPU described below). At scale 1 (`--scale 1`, the library's default), on Motorcycle " \
                   "it gives EPE 1.00 px and bad-3 2.0 %, against OpenCV SGBM's 3.00 px and 4.0 %: it **beats SGBM** (t)."


def test_committed_card_regenerates_unchanged(tmp_path):
    """weights/README.md is what model_card.py writes from weights/model_card.json (figures and
    training section reused): the template, the code and the committed card agree."""
    pytest.importorskip("matplotlib")  # the card shows the learning-curve plot
    shutil.copy(os.path.join(REPO, "weights", "model_card.json"), tmp_path)
    model_card_script.main(["--weights", os.path.join(REPO, "weights", "drnet-default.safetensors"),
                            "--reuse-training", "--reuse-eval", "--threads", "2", "--out-dir", str(tmp_path)])
    with open(os.path.join(REPO, "weights", "README.md")) as f:
        committed = f.read()
    assert (tmp_path / "README.md").read_text() == committed
    with open(os.path.join(REPO, "weights", "model_card.json")) as f:
        old = json.load(f)
    new = json.loads((tmp_path / "model_card.json").read_text())
    assert new == old


def test_verdict_judges_the_no_flags_default_on_both_real_pairs():
    """With the automatic scale's figures the verdict opens with the target on both real pairs,
    names the scales it kept with the criterion's figures, and says where it kept the worse
    answer; the summary says per pair whether it beats SGBM."""
    m = {"epe": 1.0, "bad1": 10.0, "bad2": 5.0, "bad3": 3.0, "d1": 2.0, "n": 100}
    sg = {"motorcycle": dict(m, epe=1.5, bad3=8.0), "aloe": dict(m, epe=1.5, bad3=9.0), "synth_all": dict(m, epe=9.0)}
    res = {"StereoDRNet": {"motorcycle": dict(m, epe=1.7, bad3=9.7), "aloe": dict(m, epe=1.85, bad3=12.0),
                           "synth_all": dict(m, epe=3.5)},
           cardlib.SCALED: {"motorcycle": dict(m, epe=1.3, bad3=7.0), "aloe": dict(m, epe=1.2, bad3=7.7)},
           cardlib.AUTO: {"motorcycle": dict(m, epe=1.7, bad3=9.7), "aloe": dict(m, epe=1.2, bad3=7.7),
                          "synth_all": dict(m, epe=3.5),
                          "chosen_scales": {"synth": [1.0, 1.0], "motorcycle": 1.0, "aloe": 1.5},
                          "trials": {"motorcycle": [[1.0, 1.5], [1.5, 1.6]], "aloe": [[1.0, 2.5], [1.5, 2.1]]}},
           "SGBM": sg}
    card = {"evaluation": {"synth_count": 2, "maxdisp": 96, "results": res}, "training": {"snapshot_step": 100}}
    v = cardlib.verdict(card)
    assert "Motorcycle and Aloe in EPE and bad-3. Status: not reached." in v[0]
    assert "it kept 1 on Motorcycle, 1.5 on Aloe" in v[0]
    assert "1.50 px at scale 1, 1.60 px at 1.5 on Motorcycle" in v[0]
    assert "On Motorcycle the criterion kept scale 1, whose answer is the worse one (1.70 px against 1.30 at 1.5)" in v[0]
    assert "On Aloe" not in v[0]
    s = cardlib.summary_text(res, 100, 1.0)
    assert "**beats SGBM on Aloe** and **does not beat SGBM on Motorcycle**" in s
    res[cardlib.AUTO]["motorcycle"] = dict(m, epe=1.3, bad3=7.0)
    res[cardlib.AUTO]["chosen_scales"]["motorcycle"] = 1.5
    v = cardlib.verdict(card)
    assert "Status: reached." in v[0] and "whose answer is the worse one" not in v[0]
