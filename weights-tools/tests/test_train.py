"""The trainer: losses, the synthetic stream, batch-norm freezing, checkpoints and resuming
(drnet_tools/training.py, weights-tools/train.py)."""
import numpy as np
import pytest
import torch

import train as train_script
from drnet_tools import metrics, stereodrnet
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
    channels-last weights (--channels-last), twelve applied updates of the trainer's step."""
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
    skipped = 0
    # the trainer's step: an update whose gradients are not finite (bfloat16 autocast on some
    # CPUs, now and then) is skipped, and the weights stay finite
    while len(losses) < 12:
        with torch.autocast(device_type="cpu", dtype=torch.bfloat16, enabled=amp):
            out = model(norm(b["left"]), norm(b["right"]))
        loss, _ = train.compute_losses(out, b, cfg.maxdisp)
        if train.optimizer_step(model, opt, loss):
            losses.append(float(loss.detach()))
        else:
            skipped += 1
            assert skipped <= 24, f"{skipped} updates skipped for {len(losses)} applied"
    assert all(torch.isfinite(p).all() for p in model.parameters())
    assert np.mean(losses[-3:]) < 0.8 * np.mean(losses[:3]), (losses, skipped)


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


def test_optimizer_step_skips_a_non_finite_gradient():
    torch.manual_seed(0)
    lin = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(lin.parameters(), lr=1e-2)
    before = [p.detach().clone() for p in lin.parameters()]
    x = torch.randn(4, 3)
    x[0, 0] = float("nan")
    assert not train.optimizer_step(lin, opt, lin(x).sum())
    assert all(torch.equal(a, b) for a, b in zip(before, lin.parameters()))
    assert all(p.grad is None for p in lin.parameters())
    assert train.optimizer_step(lin, opt, lin(torch.randn(4, 3)).sum())
    assert not all(torch.equal(a, b) for a, b in zip(before, lin.parameters()))
