"""The engine's operations around the network, in Python (drnet_tools/engine_ops.py): their
behaviour on made-up inputs, and their output against the engine's own (the drnet-wgpu
binary, when it is built) on a seeded synthetic pair."""
import os
import subprocess

import cv2
import numpy as np
import pytest

from drnet_tools import REPO, datasets, engine_ops, synth

ENGINE = os.environ.get("DRNET_WGPU_BIN") or os.path.join(REPO, "target", "release", "drnet-wgpu")
WEIGHTS = os.path.join(REPO, "weights", "drnet-default.safetensors")


@pytest.fixture(scope="module")
def engine_maps(tmp_path_factory):
    """The engine's disparity of a seeded 160x96 synthetic pair (8-bit PNGs) at scale 1 without
    post-processing, with --subpixel and with --median 10, at scale 1.5, and with no flags
    (--scale auto); and the images as it read them (RGB in [0, 1])."""
    if not os.path.exists(ENGINE):
        shown = ENGINE if os.environ.get("DRNET_WGPU_BIN") else "target/release/drnet-wgpu"
        pytest.skip(f"{shown} is not built, so the Python copies of --subpixel and "
                    "--median are not checked against the engine: run `cargo build --release` (or set "
                    "DRNET_WGPU_BIN)")
    d = tmp_path_factory.mktemp("engine")
    s = synth.generate(4, 96, 160, 48)
    images = {}
    for view in ("left", "right"):
        u8 = (np.clip(s[view], 0, 1) * 255 + 0.5).astype(np.uint8)
        cv2.imwrite(str(d / f"{view}.png"), u8[:, :, ::-1])
        images[view] = u8.astype(np.float32) / 255
    runs = {"raw": ["--scale", "1"], "subpixel": ["--scale", "1", "--subpixel"], "median": ["--scale", "1", "--median", "10"],
            "x1.5": ["--scale", "1.5"], "auto": []}
    maps = {}
    for name, flags in runs.items():
        cmd = [ENGINE, "infer", str(d / "left.png"), str(d / "right.png"), "--weights", WEIGHTS,
               "--out", str(d / name), "--outputs", "pfm", *flags]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, f"{' '.join(cmd)}: {r.stderr}"
        maps[name] = datasets.read_pfm(str(d / name / "left_disp.pfm"))
    return images, maps


def test_subpixel_refine_is_the_engines(engine_maps):
    """engine_ops.subpixel_refine of the engine's raw disparity against the engine's --subpixel
    (float64 here, float32 there: a pixel whose texture or curvature sits on a threshold may
    go the other way)."""
    images, maps = engine_maps
    want = maps["subpixel"]
    got = engine_ops.subpixel_refine(maps["raw"], images["left"], images["right"])
    assert got.shape == want.shape == (96, 160)
    assert np.mean(np.abs(want - maps["raw"]) > 1e-4) > 0.05  # the stage did something
    assert np.mean(np.abs(got - want) > 1e-3) < 0.002


def test_weighted_median_is_the_engines(engine_maps):
    """engine_ops.weighted_median of the engine's raw disparity against its --median 10 (the
    engine bisects to 1/1024 px: where two samples lie closer it may answer the upper one)."""
    images, maps = engine_maps
    want = maps["median"]
    got = engine_ops.weighted_median(maps["raw"], images["left"], 10)
    assert np.mean(np.abs(want - maps["raw"]) > 1e-3) > 0.5  # the filter did something
    assert np.mean(np.abs(got - want) > 1.0 / 1024 + 1e-5) < 0.002


def test_weighted_median_snaps_to_the_outline():
    rng = np.random.default_rng(5)
    h, w = 32, 40
    yy, xx = np.mgrid[0:h, 0:w]
    fg = (yy - 16) ** 2 + (xx - 18) ** 2 < 100
    img = np.where(fg[..., None], [0.8, 0.3, 0.2], [0.2, 0.5, 0.7]) + rng.normal(0, 0.02, (h, w, 3))
    img = img.clip(0, 1).astype(np.float32)
    spill = (yy - 16) ** 2 + (xx - 21) ** 2 < 100  # the disparity's disc 3 px right of the colour's
    disp = (np.where(spill, 30.0, 8.0) + rng.uniform(-2, 2, (h, w))).astype(np.float32)
    got = engine_ops.weighted_median(disp, img, 7)
    truth = np.where(fg, 30.0, 8.0)
    assert (np.abs(got - truth) > 5).sum() * 4 < (np.abs(disp - truth) > 5).sum()
    assert engine_ops.median_grid(10) == (2, 5, 7.0) and engine_ops.median_grid(13)[:2] == (3, 4)


def _slanted_plane(seed, h, w):
    """A textured plane d = a + b x rendered exactly into both views (right(x_r) = T(x_l),
    x_r = x_l - d(x_l)), the top quarter one flat grey; returns left, right, truth."""
    rng = np.random.default_rng(seed)
    waves = [(rng.uniform(0.15, 1.2), rng.uniform(-0.3, 0.3), rng.uniform(0, 6.28), rng.uniform(0.02, 0.08)) for _ in range(18)]
    a, b = rng.uniform(6, 9), rng.uniform(0.02, 0.06)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    tex = lambda u, k: 0.5 + sum(amp * np.sin(fu * u + fy * yy + ph) for fu, fy, ph, amp in waves[6 * k:6 * k + 6])
    xl = (xx + a) / (1 - b)
    left = np.stack([tex(xx, k) for k in range(3)], -1).clip(0, 1)
    right = np.stack([tex(xl, k) for k in range(3)], -1).clip(0, 1)
    left[: h // 4], right[: h // 4] = 0.5, 0.5
    return left.astype(np.float32), right.astype(np.float32), (a + b * xx).astype(np.float32)


def test_subpixel_refine_sharpens_and_leaves_flat_areas_alone():
    h, w = 24, 40
    left, right, truth = _slanted_plane(3, h, w)
    start = (truth + np.random.default_rng(4).uniform(-0.6, 0.6, (h, w))).astype(np.float32)
    got = engine_ops.subpixel_refine(start, left, right)
    assert np.mean(np.abs(got - start) > 1e-4) > 0.5  # it did something
    r = engine_ops.SUBPIXEL_RADIUS
    flat, tex = slice(0, h // 4 - r), (slice(h // 4 + r, h - 2), slice(8, w - 8))
    assert np.array_equal(got[flat], start[flat])  # textureless: left alone
    before, after = np.abs(start - truth)[tex].mean(), np.abs(got - truth)[tex].mean()
    assert before > 0.2 and after < 0.4 * before, (before, after)


def test_resize_is_the_engines():
    """engine_ops.resize: the engine's triangle filter (tests/image.rs: resize_hand_computed)."""
    np.testing.assert_array_equal(engine_ops.resize(np.array([[0.0, 3.0]]), 1, 4), [[0.0, 0.75, 2.25, 3.0]])
    np.testing.assert_array_equal(engine_ops.resize(np.array([[0.0, 4.0, 8.0, 12.0]]), 1, 2), [[2.5, 9.5]])
    x = np.random.default_rng(3).random((7, 9, 3)).astype(np.float32)
    np.testing.assert_allclose(engine_ops.resize(x, 7, 9), x, atol=1e-7)
    # a ramp halved: each output sample is the mean position of its two source pixels
    # (symmetric taps 1/4, 3/4, 3/4, 1/4), away from the clamped ends; enlarged 1.5 times it
    # is interpolated linearly between the pixel centres
    ramp = np.tile(np.arange(20, dtype=np.float32), (6, 1))
    np.testing.assert_allclose(engine_ops.resize(ramp, 6, 10)[:, 1:-1], np.tile(np.arange(1, 9) * 2 + 0.5, (6, 1)), atol=1e-5)
    np.testing.assert_allclose(engine_ops.resize(ramp, 6, 30)[:, 1:-1], np.tile((np.arange(1, 29) + 0.5) / 1.5 - 0.5, (6, 1)), atol=1e-5)
    assert engine_ops.network_size(500, 741, 1.5) == (750, 1112) and engine_ops.network_size(5, 7, 1.0) == (5, 7)
    assert engine_ops.network_size(370, 427, 1.5) == (555, 641)  # 640.5 rounds up, as in the engine


def test_lr_consistency_by_hand():
    """The automatic scale's criterion on a row worked by hand (tests/model.rs has the same):
    matches inside the image count, the right disparity sampled linearly."""
    left = np.array([[0.0, 1.0, 1.5, 10.0]])
    right = np.array([[2.0, 4.0, 6.0, 8.0]])
    assert engine_ops.lr_consistency(left, right) == 1.5
    assert engine_ops.lr_consistency(np.full((1, 2), 5.0), np.ones((1, 2))) == float("inf")


def test_auto_scale_range_check():
    """1.5 runs only when 1.5 x the 99.5 % quantile (lower rank) leaves AUTO_MARGIN under maxdisp."""
    d = np.linspace(0, 60, 1001, dtype=np.float32)  # rank floor(0.995 * 1000) = 995 -> 59.7
    assert engine_ops.lower_quantile(d, engine_ops.AUTO_QUANTILE) == pytest.approx(59.7, abs=1e-4)
    assert engine_ops.auto_scale_allows(1.5, d, 96)        # 89.55 <= 92
    assert not engine_ops.auto_scale_allows(1.5, d * 1.05, 96)  # 94.0 > 92


def test_auto_scale_is_the_engines(engine_maps):
    """The engine with no flags (--scale auto) answers exactly as at scale 1 or at 1.5, and
    at the scale NetworkMethod(scale="auto") picks for the same pair."""
    from drnet_tools.evaluation import NetworkMethod, load_network

    images, maps = engine_maps
    same = [s for s, k in ((1.0, "raw"), (1.5, "x1.5")) if np.array_equal(maps["auto"], maps[k])]
    assert len(same) == 1, "the automatic scale's answer is neither scale 1's nor 1.5's"
    _, model = load_network(weights=WEIGHTS)
    auto = NetworkMethod(model, scale="auto")
    auto(images["left"], images["right"])
    assert auto.chosen == same
