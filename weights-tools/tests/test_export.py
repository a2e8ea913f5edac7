"""The weight-file exporter (drnet_tools/export.py, weights-tools/export.py)."""
import os

import pytest
import torch
from safetensors import safe_open

import export as export_script
from drnet_tools.export import export_model, export_state_dict, load_safetensors
from drnet_tools.stereodrnet import StereoDRNetConfig, infer

CFG = StereoDRNetConfig(maxdisp=16, feature_blocks=[1, 1, 1])  # the trained_like_model fixture's default


def assert_same_state(a, b):
    sa = {k: v for k, v in a.state_dict().items() if "num_batches" not in k}
    sb = {k: v for k, v in b.state_dict().items() if "num_batches" not in k}
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def test_round_trip_f32_exact(tmp_path, trained_like_model):
    m = trained_like_model()
    p = tmp_path / "w.safetensors"
    export_model(m, str(p))
    cfg, m2 = load_safetensors(str(p))
    assert cfg == CFG
    assert_same_state(m, m2)
    with safe_open(str(p), "pt") as f:
        meta = f.metadata()
        keys = list(f.keys())
        assert all(f.get_tensor(k).dtype == torch.float32 for k in keys)
    assert meta["format"] == "drnet-wgpu" and meta["format_version"] == "1"
    assert StereoDRNetConfig.from_json(meta["config"]) == CFG
    assert not any("num_batches_tracked" in k for k in keys)
    assert "feature.conv2.bn.running_var" in keys and "pool.conv35.bias" in keys
    x = torch.rand(1, 3, 32, 32)
    with torch.no_grad():
        a, b = infer(m, x, x), infer(m2, x, x)
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_export_is_deterministic(tmp_path, trained_like_model):
    m = trained_like_model()
    export_model(m, str(tmp_path / "a.safetensors"))
    export_model(m, str(tmp_path / "b.safetensors"))
    assert (tmp_path / "a.safetensors").read_bytes() == (tmp_path / "b.safetensors").read_bytes()


def test_f16_export_loads(tmp_path, trained_like_model):
    m = trained_like_model()
    p = tmp_path / "w16.safetensors"
    export_model(m, str(p), half=True)
    with safe_open(str(p), "pt") as f:
        assert all(f.get_tensor(k).dtype == torch.float16 for k in f.keys())
        assert f.metadata()["dtype"] == "f16"
    cfg, m2 = load_safetensors(str(p))
    for k, v in m.state_dict().items():
        if v.is_floating_point():
            assert torch.equal(m2.state_dict()[k], v.half().float()), k
    assert os.path.getsize(p) < 0.55 * sum(v.numel() * 4 for v in m.state_dict().values())


@pytest.mark.parametrize("wrap", ["model", "state_dict", "raw"])
def test_cli_dataparallel_checkpoint(tmp_path, wrap, trained_like_model):
    m = trained_like_model()
    sd = {"module." + k: v for k, v in m.state_dict().items()}
    if wrap == "raw":
        ckpt, extra = sd, ["--config", CFG.to_json()]
    else:
        ckpt, extra = {wrap: sd, "config": CFG.to_dict(), "epoch": 3}, []
    cp = tmp_path / "ckpt.pt"
    torch.save(ckpt, cp)
    out = tmp_path / "out.safetensors"
    export_script.main([str(cp), str(out)] + extra)
    cfg, m2 = load_safetensors(str(out))
    assert cfg == CFG
    assert_same_state(m, m2)


def test_cli_config_json_string_in_checkpoint(tmp_path, trained_like_model):
    m = trained_like_model()
    cp = tmp_path / "ckpt.pt"
    torch.save({"model": m.state_dict(), "config": CFG.to_json()}, cp)
    out = tmp_path / "o.safetensors"
    export_script.main([str(cp), str(out), "--half"])
    cfg, _ = load_safetensors(str(out))
    assert cfg == CFG


def test_raw_state_dict_without_config_fails(tmp_path, trained_like_model):
    cp = tmp_path / "ckpt.pt"
    torch.save(trained_like_model().state_dict(), cp)
    with pytest.raises(SystemExit):
        export_script.main([str(cp), str(tmp_path / "o.safetensors")])


def test_mismatched_state_dict_rejected(tmp_path, trained_like_model):
    m = trained_like_model()
    other = StereoDRNetConfig(maxdisp=16, feature_blocks=[1, 1, 2])
    with pytest.raises(ValueError):
        export_state_dict(m.state_dict(), other, str(tmp_path / "x.safetensors"))
    norefine = StereoDRNetConfig(maxdisp=16, feature_blocks=[1, 1, 1], refinement=False)
    with pytest.raises(ValueError):
        export_state_dict(m.state_dict(), norefine, str(tmp_path / "y.safetensors"))

