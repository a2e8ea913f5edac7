"""No leak over many calls: this process's resident memory stays flat while the same calls
repeat (every array in and out is copied or handed to numpy, the device's buffers are reused)."""

import gc

import numpy as np

import drnet_wgpu as dw
from conftest import rss_bytes


def growth(call, warm=5, n=40) -> float:
    """MiB of resident memory gained over n calls after warm ones."""
    for _ in range(warm):
        call()
    gc.collect()
    before = rss_bytes()
    for _ in range(n):
        call()
    gc.collect()
    return (rss_bytes() - before) / 2**20


def test_infer_rss_flat(sample_pair):
    engine = dw.Engine(scale=1.0)
    left, right = (x[:96, :128] for x in sample_pair)
    # each call takes 2 x 147 KiB of images (as f32) and gives 3 x 48 KiB of maps: a leak of
    # the maps is 2.8 MiB over 20 calls, of everything 8.6 MiB
    g = growth(lambda: engine.infer(left, right, focal=700.0, baseline=0.1), warm=3, n=20)
    assert g < 2.0, f"{g:.1f} MiB over 20 calls"


def test_fusion_rss_flat(synth_rgbd):
    seq = dw.RgbdSequence(synth_rgbd)
    f = seq[0]
    vol = dw.Volume(voxel=0.01)
    # 75 KiB of depth and 225 KiB of colour in a call, 1 MiB of raycast maps out
    g = growth(lambda: (vol.integrate(f["depth"], seq.intrinsics, f["pose"], color=f["color"]), vol.raycast(seq.intrinsics, f["pose"])))
    assert g < 2.0, f"{g:.1f} MiB over 40 calls"
    g = growth(lambda: vol.extract_mesh(), warm=2, n=10)
    assert g < 2.0, f"{g:.1f} MiB over 10 meshes"


def test_engines_and_volumes_are_freed():
    """Made and dropped again and again: their device memory (host memory on a CPU adapter) goes."""
    g = growth(lambda: dw.Volume(voxel=0.01, blocks=4096), warm=2, n=10)  # 24 MiB of voxels each
    assert g < 8.0, f"{g:.1f} MiB over 10 volumes"
    left = np.random.default_rng(1).random((64, 96, 3), dtype=np.float32)
    g = growth(lambda: dw.Engine(scale=1.0).infer(left, left), warm=2, n=4)  # 10 MiB of weights each
    assert g < 8.0, f"{g:.1f} MiB over 4 engines"
