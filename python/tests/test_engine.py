"""Engine: the README's example against the command line's outputs on the bundled pair, the
input forms, the batch form, and bad input raising the right exception."""

import re

import numpy as np
import pytest

import drnet_wgpu as dw
from conftest import ROOT, SAMPLES, read_pfm, run_cli

FOCAL, BASELINE = 721.5, 0.54


def readme_example() -> str:
    """The README's Python example (the first ```python block of its Python section)."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Python"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.fixture(scope="module")
def cli_out(cli, tmp_path_factory):
    """`drnet-wgpu infer` on the sample pair with its defaults (scale auto) and a camera."""
    out = tmp_path_factory.mktemp("cli")
    run_cli(cli, "infer", SAMPLES / "left.png", SAMPLES / "right.png", "--out", out, "--focal", FOCAL, "--baseline", BASELINE)
    return out


@pytest.fixture(scope="module")
def readme_out():
    """What the README's example leaves behind (run in the repository's root, as it says)."""
    import os

    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        ns: dict = {}
        exec(compile(readme_example(), "README.md", "exec"), ns)
    finally:
        os.chdir(cwd)
    return ns


def test_readme_example_equals_the_command_line(readme_out, cli_out):
    out = readme_out["out"]
    assert isinstance(readme_out["engine"], dw.Engine)
    d = out["disparity"]
    assert d.shape == (250, 370) and d.dtype == np.float32
    np.testing.assert_array_equal(d, read_pfm(cli_out / "left_disp.pfm"))
    # the KITTI PNG the command line writes is the same disparity at 1/256 px
    kitti = dw.read_disparity(cli_out / "left_disp.png")
    q = np.clip(np.floor(d.astype(np.float64) * 256 + 0.5), 1, 65535)  # rounded half up, as the writer rounds
    np.testing.assert_array_equal(kitti, np.where(d > 0, q / 256, np.inf).astype(np.float32))
    # depth: the command line's PFM (inf where the disparity is not valid)
    np.testing.assert_array_equal(out["depth"], read_pfm(cli_out / "left_depth.pfm"))
    occ = out["occlusion"]
    assert occ.shape == d.shape and occ.dtype == np.float32 and 0 <= occ.min() and occ.max() <= 1
    assert out["scale"] in (1.0, 1.5)


def test_confidence_equals_the_command_line(readme_out, cli_out, sample_pair):
    """confidence=True gives the network's confidence: the command line's <stem>_conf.png is it x 255."""
    engine = readme_out["engine"]
    out = engine.infer(*sample_pair, confidence=True)
    c = out["confidence"]
    assert c.shape == (250, 370) and c.dtype == np.float32
    assert 0.0 <= c.min() and c.max() <= 1.0 and c.max() - c.min() > 0.5, (c.min(), c.max())
    png = dw.load_image(cli_out / "left_conf.png")[..., 0]
    # the writer's rounding: the product in f32, then half away from zero
    y = (np.clip(c, 0, 1) * np.float32(255)).astype(np.float64)
    np.testing.assert_array_equal(np.round(png * 255), np.floor(y + 0.5))
    assert "confidence" not in engine.infer(*(a[:64, :96] for a in sample_pair))


def test_winograd_option(sample_pair):
    left, right = (a[:64, :128] for a in sample_pair)
    base = dw.Engine(scale=1.0).infer(left, right)["disparity"]
    off = dw.Engine(scale=1.0, winograd="off").infer(left, right)["disparity"]
    # another algorithm, the same convolution: equal to rounding
    assert np.abs(off - base).max() < 1e-2 and not np.array_equal(off, base)
    with pytest.raises(ValueError, match="f4"):
        dw.Engine(winograd="fast")


def test_input_forms_give_the_same_answer(sample_pair):
    """uint8, float64, a non-contiguous view, HxWx4 and infer_batch: one answer (scale 1, on a
    128x192 crop of the sample: seven runs, cheap)."""
    engine = dw.Engine(scale=1.0)
    left, right = (a[:128, :192] for a in sample_pair)
    ref = engine.infer(left, right)["disparity"]
    assert np.isfinite(ref).all() and ref.std() > 0.5
    u8 = [np.round(x * 255).astype(np.uint8) for x in (left, right)]
    np.testing.assert_array_equal(engine.infer(*u8)["disparity"], ref)
    np.testing.assert_array_equal(engine.infer(left.astype(np.float64), right.astype(np.float64))["disparity"], ref)
    # a view with strides (every other column of a wider array) and the alpha channel ignored
    wide = [np.repeat(x, 2, axis=1)[:, ::2] for x in (left, right)]
    assert not wide[0].flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(engine.infer(*wide)["disparity"], ref)
    rgba = [np.concatenate([x, np.full(x.shape[:2] + (1,), 0.5, np.float32)], axis=2) for x in (left, right)]
    np.testing.assert_array_equal(engine.infer(*rgba)["disparity"], ref)
    batch = engine.infer_batch([left, left[:64, :96]], [right, right[:64, :96]])
    np.testing.assert_array_equal(batch[0]["disparity"], ref)
    np.testing.assert_array_equal(batch[1]["disparity"], engine.infer(left[:64, :96], right[:64, :96])["disparity"])
    r = engine.infer(left, right, right_disparity=True)
    assert r["disparity_right"].shape == ref.shape


def test_info():
    i = dw.Engine(scale=1.0).info()
    assert i["maxdisp"] == 96 and i["refinement"] is True and i["scale"] == 1.0
    assert "drnet-default" in i["weights"] and i["adapter"] and i["backend"]
    assert dw.Engine().info()["scale"] == "auto"


def test_bad_input_raises_value_error(sample_pair):
    engine = dw.Engine(scale=1.0)
    left, right = sample_pair
    bad = [
        (left, right[:100], "equal sizes"),
        (left[..., 0:0], right, "shape"),
        (left[:, :, None], right, "shape"),
        (left.astype(np.int32), right, "dtype"),
        (left.astype(np.float16), right, "dtype"),
        (np.where(left > 0.5, np.nan, left).astype(np.float32), right, "not finite"),
        (left[:0], right[:0], "empty"),
    ]
    for l, r, what in bad:
        with pytest.raises(ValueError, match=what):
            engine.infer(l, r)
    with pytest.raises(ValueError, match="focal"):
        engine.infer(left, right, focal=700.0)
    with pytest.raises(ValueError, match="positive"):
        engine.infer(left, right, focal=-1.0, baseline=0.1)
    with pytest.raises(ValueError, match="right image per left"):
        engine.infer_batch([left, left], [right])
    with pytest.raises(ValueError, match="pair 1"):
        engine.infer_batch([left, left], [right, right[:10]])


def test_bad_options_and_files(tmp_path):
    for kw, what in [({"scale": 9.0}, "scale"), ({"scale": "big"}, "scale"), ({"median": 0}, "radius"), ({"mode_window": 0}, "mode_window")]:
        with pytest.raises(ValueError, match=what):
            dw.Engine(**kw)
    with pytest.raises(FileNotFoundError, match="missing.safetensors"):
        dw.Engine(weights=tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a weight file")
    with pytest.raises(ValueError, match="junk.safetensors"):
        dw.Engine(weights=junk)
    with pytest.raises(FileNotFoundError):
        dw.load_image(tmp_path / "missing.png")


def test_device_errors(sample_pair):
    with pytest.raises(dw.DeviceError, match="no adapter matches"):
        dw.Engine(adapter="no-such-adapter")
    # a run over the memory cap: refused before any work, saying what would fit
    engine = dw.Engine(scale=1.0, max_memory=64 << 20)
    with pytest.raises(dw.OutOfDeviceMemory, match="smaller scale") as e:
        engine.infer(*sample_pair)
    assert isinstance(e.value, dw.DeviceError) and isinstance(e.value, MemoryError)
