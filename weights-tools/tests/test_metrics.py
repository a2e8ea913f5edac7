"""Disparity error metrics (drnet_tools/metrics.py)."""
import numpy as np
import pytest

from drnet_tools import metrics


def test_metrics_by_hand():
    gt = np.array([[10.0, 20.0, np.inf, 40.0]])
    pred = np.array([[10.5, 23.5, 0.0, 40.0]])
    m = metrics.metrics(pred, gt)
    assert m["n"] == 3 and m["epe"] == pytest.approx(4.0 / 3)
    assert m["bad1"] == pytest.approx(100 / 3) and m["bad3"] == pytest.approx(100 / 3)
    assert m["d1"] == pytest.approx(100 / 3)  # 3.5 px > 3 and > 5 % of 20


def test_occlusion_and_edge_regions_from_gt():
    # a foreground step (disparity 6) right of a background at 2: background x = 3..5 match
    # right-image x 1..3, covered by the foreground (x' = 6 lands at 0); x = 2 lands on 0 too
    # (a tie, not counted); x = 0, 1 match outside the right image
    gt = np.array([[2.0] * 6 + [6.0] * 6], np.float64)
    occ = metrics.left_occlusion_from_gt(gt)
    assert occ[0].tolist() == [True, True, False, True, True, True] + [False] * 6
    gt[0, 0] = np.inf
    assert not metrics.left_occlusion_from_gt(gt)[0, 0]
    near = metrics.disparity_edges_near(np.array([[2.0] * 6 + [6.0] * 6]), radius=1)
    assert near[0].tolist() == [False] * 4 + [True] * 4 + [False] * 4
    rng = np.random.default_rng(3)
    gt = np.full((20, 60), 5.0)
    gt[:, 30:] = 15.0
    gt[0, 40] = np.inf
    reg = metrics.region_metrics(gt + rng.normal(0, 1, gt.shape), gt)
    assert sum(r["n"] for r in reg.values()) == np.isfinite(gt).sum()  # a partition of the known pixels
    assert all(r["n"] > 0 for r in reg.values())


def test_plane_phase_metrics_see_pixel_locking():
    # plane k of a 4x-upsampled volume sits at 4k + 1.5
    assert metrics.plane_distance(np.array([1.5, 5.5, 3.5, 2.0, 0.0]), 4).tolist() == [0.0, 0.0, 2.0, 0.5, 1.5]
    rng = np.random.default_rng(5)
    gt = rng.uniform(2.0, 60.0, (40, 50))
    gt[0, 0] = np.inf
    fair = metrics.plane_phase_metrics(gt + rng.normal(0, 0.2, gt.shape), gt)
    assert all(abs(b["gt_share"] - 25.0) < 3 and abs(b["pred_share"] - 25.0) < 3 for b in fair)
    assert max(b["epe"] for b in fair) - min(b["epe"] for b in fair) < 0.03
    locked = np.round((gt - 1.5) / 4) * 4 + 1.5  # every prediction on a plane
    ph = metrics.plane_phase_metrics(locked, gt)
    assert ph[0]["pred_share"] == 100.0 and sum(b["pred_share"] for b in ph[1:]) == 0.0
    assert [b["epe"] for b in ph] == sorted(b["epe"] for b in ph) and ph[-1]["epe"] > 1.5
    assert sum(b["gt_share"] for b in ph) == pytest.approx(100.0)
    mask = np.zeros(gt.shape, bool)
    mask[:, :10] = True
    assert sum(b["gt_share"] for b in metrics.plane_phase_metrics(locked, gt, mask)) == pytest.approx(100.0)


def test_pixel_weighted_mean_counts_every_pixel_once():
    a = metrics.metrics(np.array([[1.0, 2.0]]), np.array([[1.0, 0.0]]))  # errors 0, 2
    b = metrics.metrics(np.array([[5.0]]), np.array([[1.0]]))  # error 4
    m = metrics.pixel_weighted_mean([a, b])
    assert m["epe"] == pytest.approx(2.0) and m["bad1"] == pytest.approx(200 / 3)
    assert m["n"] == 3 and m["pairs"] == 2
