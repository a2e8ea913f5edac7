"""The Ray Data pipeline (drnet_wgpu.ray_depth, python/examples/ray_depth.py) on a local Ray
cluster of two workers started here: its KITTI PNGs equal `drnet-wgpu infer --list`'s, a pair
that cannot be read is named with its error, and a worker that dies loses nothing."""

import os
import subprocess
import sys

import numpy as np
import pytest

import drnet_wgpu as dw
from conftest import ROOT, SAMPLES, run_cli, write_png

if os.environ.get("CI"):
    import ray  # CI installs Ray: this test must run there
else:
    ray = pytest.importorskip("ray")

from drnet_wgpu import ray_depth as rd  # noqa: E402


@pytest.fixture(scope="module")
def pairs_dir(tmp_path_factory):
    """Three small readable pairs (crops of the bundled ones, two sizes) in a list file, and a
    list with a fourth, corrupt one."""
    d = tmp_path_factory.mktemp("pairs")
    for sub in ("left", "right"):
        (d / sub).mkdir()
    crops = {
        "motorcycle": (SAMPLES / "left.png", SAMPLES / "right.png", np.s_[40:136, 100:228]),
        "wheel": (SAMPLES / "left.png", SAMPLES / "right.png", np.s_[150:246, 200:328]),
        "aloe": (SAMPLES / "aloe" / "aloeL.jpg", SAMPLES / "aloe" / "aloeR.jpg", np.s_[100:180, 60:180]),
    }
    for name, (l, r, crop) in crops.items():
        for sub, f in (("left", l), ("right", r)):
            write_png(d / sub / f"{name}.png", np.round(dw.load_image(f)[crop] * 255).astype(np.uint8))
    good = [f"{n}.png" for n in crops]
    (d / "good.txt").write_text("".join(f"left/{n} right/{n}\n" for n in good))
    (d / "left" / "broken.png").write_bytes(b"not a png")
    (d / "right" / "broken.png").write_bytes(b"not a png")
    (d / "all.txt").write_text("".join(f"left/{n} right/{n}\n" for n in good + ["broken.png"]))
    return d


@pytest.fixture(scope="module")
def cli_out(cli, pairs_dir):
    out = pairs_dir / "cli"
    run_cli(cli, "infer", "--list", pairs_dir / "good.txt", "--scale", "1", "--outputs", "disp", "--out", out)
    return out


@pytest.fixture
def cluster():
    """A local Ray cluster with two CPUs: two workers of one CPU each. Stopped after the test."""
    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False)
    yield
    ray.shutdown()


def test_pipeline_equals_the_command_line_and_loses_nothing(cluster, pairs_dir, cli_out, tmp_path):
    pairs = rd.read_pairs(list_file=str(pairs_dir / "all.txt"))
    assert [p[0] for p in pairs] == ["left_motorcycle", "left_wheel", "left_aloe", "left_broken"]
    out = tmp_path / "ray"
    # the worker that meets left_aloe first dies; Ray restarts it and runs its batch again
    s = rd.run(pairs, str(out), workers=2, engine={"scale": 1.0}, fail_once="left_aloe", progress=True)
    print(rd.format_summary(s))
    assert (out / ".left_aloe.failed-once").exists(), "the injected worker failure did not happen"
    assert s["pairs"] == 4 and s["ok"] == 3 and s["lost"] == []
    assert list(s["failed"]) == ["left_broken"] and "ValueError" in s["failed"]["left_broken"] and "broken.png" in s["failed"]["left_broken"]
    assert len(s["workers"]) >= 2 and sum(s["workers"].values()) == 4 and s["pairs_per_s"] > 0
    for stem in ("left_motorcycle", "left_wheel", "left_aloe"):
        got, want = dw.read_disparity(out / f"{stem}_disp.png"), dw.read_disparity(cli_out / f"{stem}_disp.png")
        assert got.shape == want.shape and np.isfinite(got).mean() > 0.9
        np.testing.assert_array_equal(got, want, err_msg=stem)
    assert not (out / "left_broken_disp.png").exists()


def test_example_script(pairs_dir, cli_out, tmp_path):
    """The example end to end: it starts its own local cluster, writes the outputs, exits 0."""
    out = tmp_path / "example"
    p = subprocess.run(
        [sys.executable, str(ROOT / "python" / "examples" / "ray_depth.py"), "--list", str(pairs_dir / "good.txt"), "--out", str(out), "--workers", "2", "--json", str(tmp_path / "s.json")],
        capture_output=True, text=True, timeout=900,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    assert "3 of 3 pairs" in p.stdout and "pairs/s" in p.stdout, p.stdout
    for stem in ("left_motorcycle", "left_wheel", "left_aloe"):
        np.testing.assert_array_equal(dw.read_disparity(out / f"{stem}_disp.png"), dw.read_disparity(cli_out / f"{stem}_disp.png"))
    bad = subprocess.run([sys.executable, str(ROOT / "python" / "examples" / "ray_depth.py"), "--list", str(pairs_dir / "missing.txt"), "--out", str(out)], capture_output=True, text=True)
    assert bad.returncode == 2 and "missing.txt" in bad.stderr
