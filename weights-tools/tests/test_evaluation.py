"""Scoring weight files and SGBM (drnet_tools/evaluation.py, weights-tools/evaluate.py)."""
import json

import numpy as np

import evaluate as evaluate_script
from drnet_tools import evaluation
from drnet_tools.export import export_model
from drnet_tools.stereodrnet import StereoDRNetConfig


def test_evaluate_runs_every_head(trained_like_model):
    rng = np.random.default_rng(11)
    left, right = (rng.uniform(0, 1, (40, 70, 3)).astype(np.float32) for _ in range(2))  # not a multiple of 32
    m = trained_like_model()
    heads = evaluation.run_heads(m, left, right)
    assert list(heads) == list(evaluation.HEADS)
    for d in heads.values():
        assert d.shape == (40, 70) and np.isfinite(d).all() and d.std() > 0
    assert len({float(d.mean()) for d in heads.values()}) == 4  # four different answers
    np.testing.assert_array_equal(evaluation.run_network(m, left, right), heads["disp_refined"])
    method = evaluation.NetworkMethod(m)
    d, valid = method(left, right, 16)
    assert valid is None and list(method.heads) == list(evaluation.HEADS)
    np.testing.assert_array_equal(d, heads["disp_refined"])
    flat = trained_like_model(StereoDRNetConfig(maxdisp=16, feature_blocks=[1, 1, 1], refinement=False))
    h = evaluation.run_heads(flat, left, right)
    assert "disp_refined" not in h
    np.testing.assert_array_equal(evaluation.run_network(flat, left, right), h["disp3"])


def test_sgbm_hole_filling_takes_the_farther_neighbour():
    d = np.array([[5.0, -1.0, -1.0, 9.0, -1.0]], np.float32)
    f = evaluation.fill_holes(d, d >= 0)
    assert f.tolist() == [[5.0, 5.0, 5.0, 9.0, 9.0]]


def test_evaluate_scores_each_method_on_the_synthetic_set(trained_like_model):
    methods = {"net": evaluation.NetworkMethod(trained_like_model()),
               "SGBM": lambda l, r, md: evaluation.sgbm(l, r, md)}
    res = evaluation.evaluate(methods, synth_count=2, synth_hw=(64, 128), synth_maxdisp=16, motorcycle=False,
                              aloe=False)
    for name in methods:
        assert res[name]["synth_all"]["pairs"] == 2 and res[name]["synth_all"]["n"] > res[name]["synth_noc"]["n"] > 0
    assert 0 < res["SGBM"]["synth_density_before_fill"] <= 100 and "synth_density_before_fill" not in res["net"]
    md = evaluation.to_markdown(res)
    assert "| net | synth_all |" in md and "| SGBM | synth_noc |" in md


def test_evaluate_command_line(tmp_path, trained_like_model, capsys):
    w = tmp_path / "w.safetensors"
    export_model(trained_like_model(), str(w))
    out = tmp_path / "res.json"
    evaluate_script.main(["--weights", str(w), "--sgbm", "--mode-window", "2", "--synth-count", "1",
                          "--synth-size", "64", "128", "--synth-maxdisp", "16", "--no-motorcycle", "--no-aloe",
                          "--threads", "1", "--json", str(out), "--markdown"])
    res = json.loads(out.read_text())
    assert set(res) == {"SGBM", "w.safetensors", "w.safetensors +-2"}
    assert "| w.safetensors +-2 | synth_all |" in capsys.readouterr().out


def test_auto_scale_keeps_the_more_consistent_scale(trained_like_model):
    """NetworkMethod(scale="auto"): the answer of one of AUTO_SCALES, the one whose d3 has the
    smaller left-right inconsistency among those the range check lets run; the heads are that
    scale's (left views only)."""
    from drnet_tools import engine_ops
    rng = np.random.default_rng(12)
    left, right = (rng.uniform(0, 1, (40, 70, 3)).astype(np.float32) for _ in range(2))
    m = trained_like_model()
    auto = evaluation.NetworkMethod(m, scale="auto")
    d, _ = auto(left, right)
    assert list(auto.heads) == list(evaluation.HEADS)
    first, h1 = evaluation.NetworkMethod(m).at(left, right, 1.0, right_view=True)
    lr = {1.0: engine_ops.lr_consistency(h1["disp3"], h1[evaluation.RIGHT_D3])}
    if engine_ops.auto_scale_allows(1.5, first, m.cfg.maxdisp):
        _, h2 = evaluation.NetworkMethod(m).at(left, right, 1.5, right_view=True)
        lr[1.5] = engine_ops.lr_consistency(h2["disp3"], h2[evaluation.RIGHT_D3])
    want = min(lr, key=lr.get)
    assert auto.chosen == [want]
    np.testing.assert_array_equal(d, evaluation.NetworkMethod(m, scale=want)(left, right)[0])
