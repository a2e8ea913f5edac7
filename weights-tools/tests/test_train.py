"""Tests of the trainer (weights-tools/train.py) and the dataset readers."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import train as train_script
from drnet_tools import datasets, engine_ops, evaluation, metrics, stereodrnet
from drnet_tools import training as train

TINY = dict(maxdisp=16, refinement=True, feature_blocks=[1, 1, 1])


def _tiny_batch(n=2):
    stream = train.SynthStream((32, 64), n, 16, scene_hw=(48, 96))
    return stream.get(0)


def test_losses_and_metrics_on_perfect_prediction():
    b = _tiny_batch(1)
    gt2 = torch.cat([b["disp_left"], b["disp_right"]], 1)
    out = {"disp1": gt2, "disp2": gt2, "disp3": gt2, "disp_refined": b["disp_left"],
           "occlusion_logit": (b["occ_left"] * 2 - 1) * 50}
    total, terms = train.compute_losses(out, b, 16)
    assert terms["disp1"] == pytest.approx(0.0, abs=1e-6)
    assert terms["refined"] == pytest.approx(0.0, abs=1e-6)
    assert terms["occlusion"] < 1e-6
    met = train.tensor_metrics(b["disp_left"] + 2.0, b["disp_left"], 16)
    assert met["epe"] == pytest.approx(2.0, abs=1e-5)
    assert met["bad1"] == pytest.approx(100.0) and met["bad3"] == pytest.approx(0.0)


def test_training_metrics_are_the_evaluations():
    """The trainer's logged and validation metrics are metrics.metrics() of its tensors (a
    prediction with gradients, a mask, unknown and out-of-range ground truth)."""
    b = _tiny_batch(1)
    gt = b["disp_left"].clone()
    gt[..., :3] = float("inf")
    gt[..., 3:5] = 40.0  # beyond maxdisp 16
    pred = (gt.nan_to_num(posinf=0.0) + torch.randn_like(gt) * 3).requires_grad_()
    noc = ~b["occ_left"].bool()
    got = train.tensor_metrics(pred, gt, 16, noc)
    want = metrics.metrics(pred.detach().numpy(), gt.numpy(), noc.numpy(), 16)
    assert got == want and 0 < got["n"] < gt.numel()


def test_loss_masks_invalid_ground_truth():
    b = _tiny_batch(1)
    b["disp_left"][..., :10] = float("inf")
    b["disp_right"][..., :10] = 100.0  # beyond maxdisp
    out = {"disp3": torch.cat([b["disp_left"], b["disp_right"]], 1).nan_to_num(posinf=0.0)}
    total, terms = train.compute_losses(out, b, 16)
    assert np.isfinite(terms["disp3"])


def test_distribution_loss():
    """--dist-loss: the target is a distribution peaked at the gt; a cost volume whose softmax
    is that peak scores lower than a flat or a shifted one; compute_losses adds the term per
    head (and none without it); the coarser grid (stride 2) gives a similar value."""
    gt = torch.tensor([[[[3.0, 10.25], [7.5, 0.0]]]])  # (1, 1, 2, 2)
    q = train.distribution_target(gt, 16, 1.5)
    assert q.shape == (1, 1, 16, 2, 2)
    assert torch.allclose(q.sum(2), torch.ones(1, 1, 2, 2))
    assert q[0, 0, :, 0, 0].argmax() == 3 and q[0, 0, :, 0, 1].argmax() == 10
    # costs at 4 planes (of 16 disparities), 8 x 8 pixels from 2 x 2
    torch.manual_seed(0)
    b = _tiny_batch(1)
    gl = b["disp_left"][..., :8, :8].clamp(0, 15)
    mask = torch.ones_like(gl, dtype=torch.bool)
    planes = torch.arange(4, dtype=torch.float32).view(1, 1, 4, 1, 1) * 4 + 1.5
    g4 = torch.nn.functional.avg_pool2d(gl, 4).unsqueeze(2)
    good = (planes - g4).abs() * 1.0  # low cost at the gt's plane
    flat = torch.zeros_like(good)
    far = (planes - (15 - g4)).abs() * 1.0
    loss = lambda c: float(train.distribution_loss(c, gl, mask, 16, 1.5))
    assert loss(good) < loss(flat) < loss(far)
    assert abs(train.distribution_loss(good, gl, mask, 16, 1.5, stride=2) - loss(good)) < 0.5
    # wired into compute_losses with the heads' costs
    gt2 = torch.cat([b["disp_left"], b["disp_right"]], 1)
    h, w = gt2.shape[-2:]
    cost = torch.randn(1, 2, 4, h // 4, w // 4, requires_grad=True)
    out = {"disp3": gt2 + 0.5, "cost3": cost}
    total, terms = train.compute_losses(out, b, 16, dist_weight=0.5)
    assert "dist3" in terms and terms["dist3"] > 0
    total.backward()
    assert cost.grad is not None and torch.isfinite(cost.grad).all() and cost.grad.abs().sum() > 0
    _, terms = train.compute_losses(out, b, 16)
    assert "dist3" not in terms


@pytest.mark.parametrize("amp,cl", [(False, False), (True, False), (True, True)])
def test_few_steps_reduce_loss_on_fixed_batch(amp, cl):
    """Also under bfloat16 autocast (train.py --amp, as on CUDA and AMX CPUs) and with
    channels-last weights (--channels-last)."""
    torch.manual_seed(0)
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    cfg = stereodrnet.StereoDRNetConfig(**TINY)
    model = stereodrnet.StereoDRNet(cfg)
    model.train()
    if cl:
        train.channels_last(model)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3, betas=(0.9, 0.999))
    b = _tiny_batch(2)
    norm = stereodrnet.normalize
    losses = []
    for _ in range(12):
        with torch.autocast(device_type="cpu", dtype=torch.bfloat16, enabled=amp):
            out = model(norm(b["left"]), norm(b["right"]))
        loss, _ = train.compute_losses(out, b, cfg.maxdisp)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-3:]) < 0.8 * np.mean(losses[:3]), losses


def test_train_main_resumes(tmp_path):
    args = ["--ckpt-dir", str(tmp_path), "--maxdisp", "16", "--feature-blocks", "1", "1", "1",
            "--crop", "32", "64", "--batch", "1", "--steps", "2", "--log-every", "1",
            "--val-every", "2", "--val-count", "1", "--threads", "1", "--warmup", "0"]
    assert train_script.main(args) == 2
    assert (tmp_path / "ckpt_latest.pt").exists()
    assert (tmp_path / "train_log.csv").read_text().count("\n") == 3  # header + 2 rows
    assert (tmp_path / "val_log.csv").exists()
    args[args.index("--steps") + 1] = "3"
    # resumed with the CPU speed options: the checkpoint and the export stay the same format
    assert train_script.main(args + ["--amp", "--channels-last"]) == 3
    ck = torch.load(tmp_path / "ckpt_latest.pt", weights_only=False)
    assert ck["step"] == 3 and ck["config"]["maxdisp"] == 16
    train.export_weights(str(tmp_path / "ckpt_latest.pt"), str(tmp_path / "w.safetensors"), True)
    assert (tmp_path / "w.safetensors").stat().st_size > 0


def test_frozen_batch_norm_trains_as_it_infers(tmp_path):
    args = ["--ckpt-dir", str(tmp_path), "--maxdisp", "16", "--feature-blocks", "1", "1", "1",
            "--crop", "32", "64", "--batch", "1", "--steps", "2", "--log-every", "1",
            "--val-every", "0", "--threads", "1", "--warmup", "0", "--freeze-bn-at", "1",
            "--bn-recalib", "3"]
    assert train_script.main(args) == 2
    ck2 = torch.load(tmp_path / "ckpt_latest.pt", weights_only=False)
    assert ck2["bn_frozen"]
    args[args.index("--steps") + 1] = "3"
    assert train_script.main(args) == 3  # resumes frozen, without recalibrating again
    ck3 = torch.load(tmp_path / "ckpt_latest.pt", weights_only=False)
    stats = [k for k in ck3["model"] if k.endswith("running_mean") or k.endswith("running_var")]
    assert stats
    for k in stats:
        assert torch.equal(ck2["model"][k], ck3["model"][k]), k
    weights = [k for k in ck3["model"] if k.endswith(".weight")]
    assert any(not torch.equal(ck2["model"][k], ck3["model"][k]) for k in weights)
    # in the frozen train mode the forward pass is the inference forward pass
    cfg = stereodrnet.StereoDRNetConfig.from_dict(ck3["config"])
    m = stereodrnet.StereoDRNet(cfg)
    m.load_state_dict(ck3["model"])
    b = _tiny_batch(1)
    x = (stereodrnet.normalize(b["left"]), stereodrnet.normalize(b["right"]))
    with torch.no_grad():
        train.set_train_mode(m, True)
        a = m(*x)
        m.eval()
        e = m(*x)
    for k in e:
        assert torch.allclose(a[k], e[k]), k
    # validation leaves the frozen train mode as it found it
    train.set_train_mode(m, True)
    train.validate(m, train.validation_set(1, (32, 64), 16), 16, torch.device("cpu"))
    assert m.training and not any(bn.training for bn in train.batchnorms(m))


def test_recalibrated_statistics_are_the_batch_average():
    cfg = stereodrnet.StereoDRNetConfig(**TINY)
    m = stereodrnet.StereoDRNet(cfg)
    stream = train.SynthStream((32, 64), 1, 16, scene_hw=(48, 96))
    bn = train.batchnorms(m)[0]
    seen = []
    h = bn.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].detach().mean((0, 2, 3))))
    train.recalibrate_bn(m, stream, 5, 3, torch.device("cpu"))
    h.remove()
    assert len(seen) == 6  # the feature extractor sees both views of each batch
    assert torch.allclose(bn.running_mean, torch.stack(seen).mean(0), atol=1e-6)
    assert bn.momentum == 0.1
    before = bn.running_mean.clone()
    train.recalibrate_bn(m, stream, 9, 0, torch.device("cpu"))  # 0: keep them
    assert torch.equal(bn.running_mean, before)


def test_init_weights_from_safetensors(tmp_path):
    from safetensors.torch import save_file

    cfg = stereodrnet.StereoDRNetConfig(**TINY)
    m = stereodrnet.StereoDRNet(cfg)
    sd = {k: v.half().contiguous() if v.is_floating_point() else v.contiguous()
          for k, v in m.state_dict().items() if not k.endswith("num_batches_tracked")}
    p = tmp_path / "w.safetensors"
    save_file(sd, str(p))
    m2 = stereodrnet.StereoDRNet(cfg)
    missing, unexpected = train.load_weights_file(m2, str(p))
    assert not missing and not unexpected
    k = next(iter(sd))
    assert torch.allclose(m2.state_dict()[k].float(), sd[k].float())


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


def test_export_from_checkpoint(tmp_path):
    args = ["--ckpt-dir", str(tmp_path), "--maxdisp", "16", "--feature-blocks", "1", "1", "1",
            "--crop", "32", "64", "--steps", "1", "--val-count", "0", "--threads", "1",
            "--export", str(tmp_path / "w.safetensors"), "--half"]
    train_script.main(args)
    from drnet_tools.export import load_safetensors

    cfg, model = load_safetensors(str(tmp_path / "w.safetensors"))
    assert cfg.maxdisp == 16
    # and a new run can start from it
    run2 = tmp_path / "run2"
    train_script.main(["--ckpt-dir", str(run2), "--init-weights", str(tmp_path / "w.safetensors"), "--crop", "32", "64",
                "--steps", "1", "--val-count", "0", "--threads", "1"])
    ck = torch.load(run2 / "ckpt_latest.pt", weights_only=False)
    assert ck["config"]["maxdisp"] == 16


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


def test_evaluate_metrics_and_hole_filling():
    gt = np.array([[10.0, 20.0, np.inf, 40.0]])
    pred = np.array([[10.5, 23.5, 0.0, 40.0]])
    m = metrics.metrics(pred, gt)
    assert m["n"] == 3 and m["epe"] == pytest.approx(4.0 / 3)
    assert m["bad1"] == pytest.approx(100 / 3) and m["bad3"] == pytest.approx(100 / 3)
    assert m["d1"] == pytest.approx(100 / 3)  # 3.5 px > 3 and > 5 % of 20
    d = np.array([[5.0, -1.0, -1.0, 9.0, -1.0]], np.float32)
    f = evaluation.fill_holes(d, d >= 0)
    assert f.tolist() == [[5.0, 5.0, 5.0, 9.0, 9.0]]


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


def _median_by_definition(disp, img, radius):
    """engine_ops.weighted_median's definition as a plain loop (as reference::median in Rust)."""
    step, n, ss = engine_ops.median_grid(radius)
    h, w = disp.shape
    out = np.zeros_like(disp)
    for y in range(h):
        for x in range(w):
            s = []
            for j in range(-n, n + 1):
                for i in range(-n, n + 1):
                    qy, qx = y + step * j, x + step * i
                    if 0 <= qy < h and 0 <= qx < w:
                        e2 = float(((img[qy, qx] - img[y, x]) ** 2).sum())
                        wt = np.exp(-(e2 / (2 * 0.1 ** 2) + step * step * (i * i + j * j) / (2 * ss * ss)))
                        s.append((disp[qy, qx], wt))
            s.sort(key=lambda t: t[0])
            half, acc = sum(t[1] for t in s) / 2, 0.0
            for d, wt in s:
                acc += wt
                if acc >= half:
                    out[y, x] = d
                    break
    return out


def test_weighted_median_matches_its_definition_and_snaps_to_the_outline():
    rng = np.random.default_rng(5)
    h, w = 32, 40
    yy, xx = np.mgrid[0:h, 0:w]
    fg = (yy - 16) ** 2 + (xx - 18) ** 2 < 100
    img = np.where(fg[..., None], [0.8, 0.3, 0.2], [0.2, 0.5, 0.7]) + rng.normal(0, 0.02, (h, w, 3))
    img = img.clip(0, 1).astype(np.float32)
    spill = (yy - 16) ** 2 + (xx - 21) ** 2 < 100  # the disparity's disc 3 px right of the colour's
    disp = (np.where(spill, 30.0, 8.0) + rng.uniform(-2, 2, (h, w))).astype(np.float32)
    for radius in (1, 4, 7):
        got = engine_ops.weighted_median(disp, img, radius)
        want = _median_by_definition(disp, img, radius)
        assert np.mean(np.abs(got - want) > 1e-6) < 0.01, radius
    got = engine_ops.weighted_median(disp, img, 7)
    truth = np.where(fg, 30.0, 8.0)
    assert (np.abs(got - truth) > 5).sum() * 4 < (np.abs(disp - truth) > 5).sum()
    assert engine_ops.median_grid(10) == (2, 5, 7.0) and engine_ops.median_grid(13)[:2] == (3, 4)


def _subpixel_by_definition(disp, left, right):
    """engine_ops.subpixel_refine's definition as a plain loop (as reference::subpixel in Rust)."""
    g = np.asarray(engine_ops.GREY)
    L, R = left @ g, right @ g
    h, w = disp.shape
    r = engine_ops.SUBPIXEL_RADIUS
    out = disp.astype(np.float64).copy()

    def samples(qx, qy, d):
        xs = qx - d
        x0 = int(np.floor(xs))
        if x0 < 1 or x0 > w - 3:
            return None
        f = xs - x0
        lin = lambda a: R[qy, a] * (1 - f) + R[qy, a + 1] * f
        return [lin(x0 + 1), lin(x0), lin(x0 - 1)]  # o = -1, 0, +1

    for y in range(h):
        for x in range(w):
            d = float(disp[y, x])
            if samples(x, y, d) is None:
                continue
            ls, ss = [], []
            for qy in range(max(y - r, 0), min(y + r, h - 1) + 1):
                for qx in range(max(x - r, 0), min(x + r, w - 1) + 1):
                    s = samples(qx, qy, d)
                    if s is not None:
                        ls.append(L[qy, qx])
                        ss.append(s)
            ls, ss = np.array(ls), np.array(ss)
            vl = ls.var()
            c = [1 - np.mean((ls - ls.mean()) * (ss[:, o] - ss[:, o].mean())) / np.sqrt(max(vl * ss[:, o].var(), 1e-8))
                 for o in range(3)]
            den = c[0] - 2 * c[1] + c[2]
            if vl > engine_ops.SUBPIXEL_TEXTURE and den > engine_ops.SUBPIXEL_CURVATURE:
                out[y, x] = d + np.clip((c[0] - c[2]) / (2 * den), -1, 1)
    return out.astype(np.float32)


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


def test_subpixel_refine_matches_its_definition_and_sharpens():
    h, w = 24, 40
    left, right, truth = _slanted_plane(3, h, w)
    start = (truth + np.random.default_rng(4).uniform(-0.6, 0.6, (h, w))).astype(np.float32)
    got = engine_ops.subpixel_refine(start, left, right)
    want = _subpixel_by_definition(start, left, right)
    assert np.mean(np.abs(got - want) > 1e-5) < 0.01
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
