"""The synthetic stereo generator (drnet_tools/synth.py)."""
import numpy as np
import pytest

from drnet_tools import synth

SEEDS = [0, 1, 2, 3, 11, 12]


def _disp_edges(d, thresh=1.0):
    """Pixels within 1 px (horizontally/vertically) of a disparity discontinuity."""
    gx = np.abs(np.diff(d, axis=1, prepend=d[:, :1])) > thresh
    gy = np.abs(np.diff(d, axis=0, prepend=d[:1, :])) > thresh
    e = gx | gy
    e = e | np.roll(e, 1, 1) | np.roll(e, -1, 1) | np.roll(e, 1, 0) | np.roll(e, -1, 0)
    return e


@pytest.fixture(scope="module", params=[(1, 1), (2, 1), (1, 2)], ids=["aliased", "antialias2", "detail2"])
def scenes(request):
    """Every scene test runs on hard-edged scenes, on 2x2-supersampled ones and on scenes
    drawn with twice the detail per pixel."""
    aa, k = request.param
    return {s: synth.generate(s, 96, 192, 64, photometric=False, antialias=aa, detail=k) for s in SEEDS}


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


def test_box_down_majority_layer_then_nearer():
    """antialias: a pixel's colour is the mean of its samples; its disparity and id come from
    the layer covering most samples (the nearer one on a tie), the disparity averaged over
    that layer's samples and divided by the supersampling."""
    ids = np.array([[1, 1, 2, 2],
                    [1, 2, 2, 2]], np.int16)
    d = np.array([[10.0, 10.0, 30.0, 30.0],
                  [12.0, 40.0, 8.0, 8.0]], np.float32)
    # block 0: ids 1,1,1,2 -> layer 1, (10 + 10 + 12) / 3 / 2; block 1: ids 2,2,2,2 -> all
    img = np.zeros((2, 4, 3), np.float32)
    img[:, :, 0] = [[0.0, 0.4, 0.2, 0.2], [0.8, 1.0, 0.6, 0.6]]
    out, dd, ii = synth._box_down(img, d, ids, 2)
    assert out.shape == (1, 2, 3) and dd.shape == (1, 2) and ii.shape == (1, 2)
    np.testing.assert_allclose(out[0, :, 0], [0.55, 0.4], rtol=1e-6)
    assert ii.tolist() == [[1, 2]]
    np.testing.assert_allclose(dd[0], [32.0 / 6, (30 + 30 + 8 + 8) / 4 / 2], rtol=1e-6)
    # a 2-2 tie goes to the nearer (larger disparity) layer
    ids_t = np.array([[3, 3], [4, 4]], np.int16)
    d_t = np.array([[20.0, 22.0], [6.0, 6.0]], np.float32)
    _, dt, it = synth._box_down(np.zeros((2, 2, 3), np.float32), d_t, ids_t, 2)
    assert it.tolist() == [[3]] and dt[0, 0] == pytest.approx(10.5)


def test_antialias_mixes_boundary_pixels():
    """With supersampling, the left view is the 2x2 box filter of the scene drawn twice as
    fine, and the pixels whose samples see more than one layer (mixed colours) lie on the
    boundaries of the id map and are a real share of the image."""
    for seed in (0, 1, 2):
        fine = synth.generate(seed, 96, 192, 64, photometric=False, antialias=2)
        ids = fine["id_left"]
        boundary = np.zeros(ids.shape, bool)
        boundary[:, 1:] |= ids[:, 1:] != ids[:, :-1]
        boundary[:, :-1] |= ids[:, 1:] != ids[:, :-1]
        boundary[1:] |= ids[1:] != ids[:-1]
        boundary[:-1] |= ids[1:] != ids[:-1]
        ss = 2  # the same scene drawn again from the same seed
        rng = np.random.default_rng(seed)
        layers, _ = synth._make_scene(rng, 96 * ss, 192 * ss, 64 * ss, None, ss)
        img_l, _, _, _, id_fine, _ = synth._render(layers, 96 * ss, 192 * ss, 64 * ss)
        blocks = id_fine.reshape(96, ss, 192, ss).transpose(0, 2, 1, 3).reshape(96, 192, -1)
        mixed = (blocks != blocks[..., :1]).any(-1)
        assert mixed.any() and (mixed & ~boundary).mean() < 0.01, seed
        box = img_l.reshape(96, ss, 192, ss, 3).mean(axis=(1, 3))
        np.testing.assert_allclose(fine["left"], box, atol=1e-6)
        assert mixed.mean() > 0.002, seed


def test_antialias_argument_checked():
    with pytest.raises(ValueError):
        synth.generate(0, 32, 64, 16, antialias=0)
    with pytest.raises(ValueError):
        synth.SyntheticStereo(4, 0, (32, 64), maxdisp=16, antialias_mix=1.5)
    with pytest.raises(ValueError):
        synth.generate(0, 32, 64, 16, detail=0)
    with pytest.raises(ValueError):
        synth.SyntheticStereo(4, 0, (32, 64), maxdisp=16, detail_mix=-0.1)


def test_detail_doubles_the_fine_structure():
    """detail=2: the same kind of scene with more high-frequency content per pixel (mean
    |horizontal gradient| of the left view, over 8 scenes), disparities still in range."""
    grad = lambda im: np.abs(np.diff(im, axis=1)).mean()
    g1, g2 = [], []
    for seed in range(8):
        a = synth.generate(seed, 96, 192, 64, photometric=False)
        b = synth.generate(seed, 96, 192, 64, photometric=False, detail=2)
        assert b["left"].shape == (96, 192, 3) and 0 <= b["disp_left"].min() and b["disp_left"].max() <= 63
        g1.append(grad(a["left"]))
        g2.append(grad(b["left"]))
    assert np.mean(g2) > 1.15 * np.mean(g1), (np.mean(g1), np.mean(g2))  # 1.24x on these seeds


def test_dataset_detail_mix_share():
    seeds = range(1000, 1400)
    half = synth.SyntheticStereo(4, 0, (32, 64), maxdisp=16, detail_mix=0.5)
    assert {synth.SyntheticStereo(4, 0, (32, 64), maxdisp=16).detail(s) for s in seeds} == {1}
    share = np.mean([half.detail(s) == 2 for s in seeds])
    assert 0.4 < share < 0.6
    # independent of the antialias draw
    both = synth.SyntheticStereo(4, 0, (32, 64), maxdisp=16, antialias_mix=0.5, detail_mix=0.5)
    assert 0.15 < np.mean([both.detail(s) == 2 and both.antialias(s) == 2 for s in seeds]) < 0.35


def test_dataset_antialias_mix_share():
    seeds = range(1000, 1400)
    none = synth.SyntheticStereo(4, 0, (32, 64), maxdisp=16)
    half = synth.SyntheticStereo(4, 0, (32, 64), maxdisp=16, antialias_mix=0.5)
    every = synth.SyntheticStereo(4, 0, (32, 64), maxdisp=16, antialias_mix=1.0)
    assert {none.antialias(s) for s in seeds} == {1}
    assert {every.antialias(s) for s in seeds} == {2}
    share = np.mean([half.antialias(s) == 2 for s in seeds])
    assert 0.4 < share < 0.6
    assert [half.antialias(s) for s in seeds] == [half.antialias(s) for s in seeds]
