"""Tests of the synthetic stereo generator (weights-tools/synth.py)."""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import synth  # noqa: E402

SEEDS = [0, 1, 2, 3, 11, 12]


def _disp_edges(d, thresh=1.0):
    """Pixels within 1 px (horizontally/vertically) of a disparity discontinuity."""
    gx = np.abs(np.diff(d, axis=1, prepend=d[:, :1])) > thresh
    gy = np.abs(np.diff(d, axis=0, prepend=d[:1, :])) > thresh
    e = gx | gy
    e = e | np.roll(e, 1, 1) | np.roll(e, -1, 1) | np.roll(e, 1, 0) | np.roll(e, -1, 0)
    return e


@pytest.fixture(scope="module")
def scenes():
    return {s: synth.generate(s, 96, 192, 64, photometric=False) for s in SEEDS}


def test_shapes_and_ranges(scenes):
    for s in scenes.values():
        assert s["left"].shape == (96, 192, 3) and s["right"].shape == (96, 192, 3)
        assert s["left"].dtype == np.float32 and s["disp_left"].dtype == np.float32
        for k in ("left", "right"):
            assert s[k].min() >= 0.0 and s[k].max() <= 1.0
        for k in ("disp_left", "disp_right"):
            assert np.isfinite(s[k]).all()
            assert s[k].min() >= 0.0 and s[k].max() <= 63.0
        assert s["occ_left"].dtype == bool and s["occ_right"].dtype == bool
        # most of the image is matchable, something is occluded
        assert 0.4 < (~s["occ_left"]).mean() <= 1.0


def _check_reproduction(errs_masks):
    pooled = np.concatenate([e[m] for e, m in errs_masks])
    # resampling a textured surface twice (render, then warp back) costs a little on
    # high-frequency textures; overall the reproduction is at the level of image noise
    assert np.median(pooled) < 0.005
    assert np.percentile(pooled, 90) < 0.04
    for e, m in errs_masks:
        assert m.mean() > 0.3
        assert np.median(e[m]) < 0.03
        assert np.percentile(e[m], 95) < 0.1


def test_warp_right_by_left_disparity_reproduces_left(scenes):
    em = []
    for seed, s in scenes.items():
        warped = synth.warp_right_to_left(s["right"], s["disp_left"])
        err = np.abs(warped - s["left"]).max(axis=-1)
        em.append((err, ~s["occ_left"] & ~_disp_edges(s["disp_left"])))
    _check_reproduction(em)


def test_warp_left_by_right_disparity_reproduces_right(scenes):
    em = []
    for seed, s in scenes.items():
        H, W = s["disp_right"].shape
        xs = np.arange(W, dtype=np.float32)[None, :] + s["disp_right"]
        rows = np.broadcast_to(np.arange(H)[:, None], (H, W))
        warped = synth._sample_rows(s["left"], rows, np.clip(xs, 0, W - 1))
        err = np.abs(warped - s["right"]).max(axis=-1)
        em.append((err, ~s["occ_right"] & ~_disp_edges(s["disp_right"])))
    _check_reproduction(em)


def test_occlusion_follows_left_right_consistency_rule(scenes):
    for seed, s in scenes.items():
        dl, dr = s["disp_left"], s["disp_right"]
        H, W = dl.shape
        rows = np.arange(H)[:, None]
        x = np.arange(W)[None, :]
        xr = x - dl
        xri = np.clip(np.rint(xr).astype(int), 0, W - 1)
        rule_l = (np.abs(dl - dr[rows, xri]) > 1.0) | (xr < -0.5)
        assert np.array_equal(rule_l, s["occ_left"]), seed
        xl = x + dr
        xli = np.clip(np.rint(xl).astype(int), 0, W - 1)
        rule_r = (np.abs(dr - dl[rows, xli]) > 1.0) | (xl > W - 0.5)
        assert np.array_equal(rule_r, s["occ_right"]), seed


def test_occlusion_matches_zbuffer_visibility(scenes):
    """The rule-based map agrees with true visibility (same surface seen in both views)."""
    for seed, s in scenes.items():
        dl = s["disp_left"]
        H, W = dl.shape
        xr = np.arange(W)[None, :] - dl
        xri = np.clip(np.rint(xr).astype(int), 0, W - 1)
        visible = (s["id_right"][np.arange(H)[:, None], xri] == s["id_left"]) & (xr >= -0.5)
        assert (visible == ~s["occ_left"]).mean() > 0.99, seed
        # an occluded pixel is never one that the right view shows on the same surface
        # except at rounding on steep slopes
        assert (visible & s["occ_left"]).mean() < 0.005, seed


def test_deterministic():
    a = synth.generate(5, 64, 128, 48)
    b = synth.generate(5, 64, 128, 48)
    c = synth.generate(6, 64, 128, 48)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert not np.array_equal(a["left"], c["left"])


def test_photometric_differences_present():
    s = synth.generate(3, 64, 128, 48, photometric=True)
    warped = synth.warp_right_to_left(s["right"], s["disp_left"])
    m = ~s["occ_left"] & ~_disp_edges(s["disp_left"])
    # views differ (gain/gamma/noise) but stay strongly related
    err = np.abs(warped - s["left"]).mean(-1)[m]
    assert err.mean() > 0.005
    assert np.corrcoef(warped[m].ravel(), s["left"][m].ravel())[0, 1] > 0.5


def test_disparity_range_covers_near_and_far():
    ds = np.concatenate([synth.generate(100 + i, 64, 128, 96)["disp_left"].ravel() for i in range(24)])
    assert (ds < 96 * 0.25).mean() > 0.1
    assert (ds > 96 * 0.6).mean() > 0.1


def test_dataset_wrapper_crops():
    torch = pytest.importorskip("torch")
    ds = synth.SyntheticStereo(10, base_seed=1000, crop_hw=(64, 96), maxdisp=48)
    item = ds[3]
    assert item["left"].shape == (3, 64, 96) and item["disp_left"].shape == (1, 64, 96)
    assert item["occ_left"].dtype == torch.float32
    again = ds[3]
    assert torch.equal(item["left"], again["left"])
    with pytest.raises(IndexError):
        ds[10]
