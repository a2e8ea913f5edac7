"""The sparsification curves (weights-tools/sparsification.py) on seeded errors, no model run:
the oracle's curve is the lowest any ranking gives, a ranking by the error's own noise lies
between it and a random one, and the left-right discrepancy is metrics::lr_discrepancy's
(|dL(x) - dR(x - dL)|, dR read linearly, infinite where the match leaves the image)."""
import numpy as np

import sparsification as sp


def test_the_oracle_is_the_lowest_curve_and_a_good_ranking_beats_a_random_one():
    rng = np.random.default_rng(7)
    err = rng.exponential(2.0, 20000).astype(np.float32)
    good = err + rng.normal(0, 0.5, err.shape)  # a score that knows the error roughly
    rand = rng.random(err.shape)
    oracle, noisy, random = (sp.curve(err, s) for s in (err, good, rand))
    a = {k: sp.auc(c) for k, c in (("oracle", oracle), ("noisy", noisy), ("random", random))}
    assert a["oracle"] < a["noisy"] < a["random"], a
    for o, n in zip(oracle, noisy):
        assert o[0] <= n[0] + 1e-9 and o[1] <= n[1] + 1e-6
    # every pixel kept: the same bad-3 and EPE whatever the ranking
    for c in (noisy, random):
        assert c[-1][0] == oracle[-1][0] and abs(c[-1][1] - oracle[-1][1]) < 1e-5
    assert abs(oracle[-1][0] - 100.0 * np.mean(err > 3.0)) < 1e-9


def test_lr_discrepancy_by_hand():
    left = np.array([[1.0, 1.0, 0.5, 0.0]], dtype=np.float32)
    right = np.array([[1.0, 2.0, 4.0, 8.0]], dtype=np.float32)
    got = sp.lr_discrepancy(left, right)  # drnet_tools.engine_ops's
    # x=0: x - dL = -1, outside; x=1: dR(0) = 1 -> 0; x=2: dR(1.5) = 3 -> 2.5; x=3: dR(3) = 8 -> 8
    assert np.isinf(got[0, 0])
    np.testing.assert_allclose(got[0, 1:], [0.0, 2.5, 8.0])
