"""Readers of real stereo datasets and file formats (drnet_tools/datasets.py)."""
import numpy as np
import pytest
import torch

from drnet_tools import datasets, metrics
from drnet_tools import training as train


def test_pfm_and_kitti_png_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    d = rng.uniform(0, 100, (7, 11)).astype(np.float32)
    d[0, 0] = np.inf
    datasets.write_pfm(str(tmp_path / "d.pfm"), d)
    back = datasets.read_pfm(str(tmp_path / "d.pfm"))
    assert np.array_equal(back, d)
    img = rng.random((5, 6, 3)).astype(np.float32)
    datasets.write_pfm(str(tmp_path / "c.pfm"), img)
    assert np.array_equal(datasets.read_pfm(str(tmp_path / "c.pfm")), img)
    kd = d.copy()
    kd[1, 1] = 0.0  # zero = invalid in KITTI files
    datasets.write_kitti_disp(str(tmp_path / "k.png"), kd)
    kb = datasets.read_kitti_disp(str(tmp_path / "k.png"))
    assert np.isinf(kb[0, 0]) and np.isinf(kb[1, 1])
    fin = np.isfinite(kb)
    assert np.abs(kb[fin] - kd[fin]).max() <= 1 / 512 + 1e-6


def test_middlebury_layout(tmp_path):
    import cv2

    scene = tmp_path / "Motorcycle-perfect"
    scene.mkdir()
    rng = np.random.default_rng(1)
    im = (rng.random((40, 64, 3)) * 255).astype(np.uint8)
    cv2.imwrite(str(scene / "im0.png"), im)
    cv2.imwrite(str(scene / "im1.png"), im)
    d = np.full((40, 64), 8.0, np.float32)
    d[:5] = np.inf
    datasets.write_pfm(str(scene / "disp0GT.pfm"), d)
    ds = datasets.Middlebury(str(tmp_path), crop_hw=(16, 32), scale=0.5)
    item = ds[0]
    assert item["left"].shape == (3, 16, 32)
    v = item["disp_left"][torch.isfinite(item["disp_left"])]
    assert torch.allclose(v, torch.full_like(v, 4.0))


def test_sceneflow_and_kitti_layouts(tmp_path):
    import cv2

    rng = np.random.default_rng(2)
    im = (rng.random((40, 64, 3)) * 255).astype(np.uint8)
    d = np.full((40, 64), 6.0, np.float32)
    for view in ("left", "right"):
        f = tmp_path / "sf" / "frames_cleanpass" / "TRAIN" / "A" / "0000" / view
        g = tmp_path / "sf" / "disparity" / "TRAIN" / "A" / "0000" / view
        f.mkdir(parents=True)
        g.mkdir(parents=True)
        cv2.imwrite(str(f / "0006.png"), im)
        datasets.write_pfm(str(g / "0006.pfm"), d)
    sf = datasets.SceneFlow(str(tmp_path / "sf"), crop_hw=(32, 48), split="TRAIN")
    assert len(sf) == 1
    it = sf[0]
    assert it["disp_right"].shape == (1, 32, 48) and float(it["disp_right"].max()) == 6.0
    assert float(it["occ_valid"].mean()) > 0.5
    k = tmp_path / "kitti" / "training"
    for sub in ("image_2", "image_3", "disp_occ_0"):
        (k / sub).mkdir(parents=True)
    cv2.imwrite(str(k / "image_2" / "000000_10.png"), im)
    cv2.imwrite(str(k / "image_3" / "000000_10.png"), im)
    datasets.write_kitti_disp(str(k / "disp_occ_0" / "000000_10.png"), d)
    kt = datasets.KITTI(str(tmp_path / "kitti"), crop_hw=(32, 48))
    it = kt[0]
    assert torch.isinf(it["disp_right"]).all() and float(it["occ_valid"].sum()) == 0.0
    b = train._collate([it])
    out = {"disp3": torch.zeros(1, 2, 32, 48), "disp_refined": torch.zeros(1, 1, 32, 48),
           "occlusion_logit": torch.zeros(1, 1, 32, 48)}
    total, terms = train.compute_losses(out, b, 16)
    assert terms["refined"] == pytest.approx(5.5) and terms["occlusion"] == 0.0


def test_aloe_pair_is_consistent():
    """The bundled Aloe pair at third size: the GT warps the right view onto the left (on
    pixels whose match is visible), far better than a disparity off by 2 px does."""
    left, right, gt = datasets.aloe()
    assert left.shape == right.shape == (370, 427, 3) and gt.shape == (370, 427)
    fin = np.isfinite(gt)
    assert 0.95 < fin.mean() < 0.98 and 14 < gt[fin].min() and gt[fin].max() < 71
    occ = metrics.left_occlusion_from_gt(gt)
    h, w = gt.shape
    xs = np.arange(w)[None, :] - np.where(fin, gt, 0)
    ok = fin & ~occ & (xs >= 0)

    def err(shift):
        x = np.clip(xs - shift, 0, w - 1)
        x0 = np.floor(x).astype(int)
        f = (x - x0)[..., None]
        warped = right[np.arange(h)[:, None], x0] * (1 - f) + right[np.arange(h)[:, None], np.minimum(x0 + 1, w - 1)] * f
        return np.abs(warped - left).mean(-1)[ok].mean()

    assert err(0) < 0.05 and err(0) * 2 < err(2), (err(0), err(2))


def _write_room(seq, rng, frames=2, hw=(40, 64)):
    """A folder in examples/synth_stereo's layout: left/, right/, gt/disparity/ and gt/occlusion/."""
    import cv2

    for sub in ("left", "right", "gt/disparity", "gt/occlusion"):
        (seq / sub).mkdir(parents=True)
    for i in range(frames):
        name = f"{i:06d}"
        im = (rng.random((*hw, 3)) * 255).astype(np.uint8)
        cv2.imwrite(str(seq / "left" / f"{name}.png"), im)
        cv2.imwrite(str(seq / "right" / f"{name}.png"), im[:, ::-1])
        d = rng.uniform(2, 12, hw).astype(np.float32)
        datasets.write_pfm(str(seq / "gt" / "disparity" / f"{name}.pfm"), d)
        occ = np.zeros((*hw, 3), np.uint8)
        occ[:, : 3 + i] = 255
        cv2.imwrite(str(seq / "gt" / "occlusion" / f"{name}.png"), occ)


def test_rooms_layout(tmp_path):
    rng = np.random.default_rng(2)
    _write_room(tmp_path / "room-10000", rng)
    _write_room(tmp_path / "room-10001", rng, frames=1)
    ds = datasets.Rooms(str(tmp_path), crop_hw=(32, 48))
    assert len(ds) == 3
    s = ds.load(1)
    want = datasets.read_pfm(str(tmp_path / "room-10000" / "gt" / "disparity" / "000001.pfm"))
    assert np.array_equal(s["disp_left"], want)
    # the occlusion target is the PNG's, valid where the disparity is known; no right disparity
    assert s["occ_left"][:, :4].all() and not s["occ_left"][:, 4:].any()
    assert s["occ_valid"].all() and np.isinf(s["disp_right"]).all()
    item = ds[0]
    assert item["left"].shape == (3, 32, 48) and item["occ_valid"].shape == (1, 32, 48)
    with pytest.raises(FileNotFoundError):
        datasets.Rooms(str(tmp_path / "none"))


def test_room_mix_is_a_seeded_share_of_the_batches(tmp_path):
    rng = np.random.default_rng(3)
    _write_room(tmp_path / "room-10000", rng, hw=(48, 96))
    rooms = train.DatasetStream(datasets.Rooms(str(tmp_path), crop_hw=(32, 64)), 1)
    synth = train.SynthStream((32, 64), 1, 16, scene_hw=(48, 96))
    mixed = train.MixedStream(synth, rooms, 0.5, seed=0)
    sources = [mixed.source(s) for s in range(400)]
    assert 0.4 < sources.count("rooms") / 400 < 0.6
    assert sources == [train.MixedStream(synth, rooms, 0.5, seed=0).source(s) for s in range(400)]
    step = sources.index("rooms")
    assert torch.equal(mixed.get(step)["disp_left"], rooms.get(step)["disp_left"])
    step = sources.index("synth")
    assert torch.equal(mixed.get(step)["disp_left"], synth.get(step)["disp_left"])
    # the room validation frames are cropped to multiples of 32
    val = train.room_validation_set(str(tmp_path), 8)
    assert len(val) == 2 and val[0]["left"].shape == (1, 3, 32, 96)
