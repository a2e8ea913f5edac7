"""Shared fixtures: the command-line binary and the example that writes the synthetic sequence
(built by `cargo test --release` / `cargo build --release --examples`, else built here), the
bundled sample pair and one engine per session (its device is shared by every test)."""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"


def _built(kind: str, name: str) -> Path:
    """target/release/NAME (kind "bin") or target/release/examples/NAME, built when missing."""
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    path = target / "release" / ("examples" if kind == "example" else "") / name
    if not path.exists():
        flag = ["--example", name] if kind == "example" else ["--bin", name]
        subprocess.run(["cargo", "build", "--release", "--locked", *flag], cwd=ROOT, check=True)
    return path


@pytest.fixture(scope="session")
def cli() -> Path:
    return _built("bin", "drnet-wgpu")


def run_cli(cli: Path, *args) -> subprocess.CompletedProcess:
    p = subprocess.run([str(cli), *map(str, args)], capture_output=True, text=True)
    assert p.returncode == 0, f"drnet-wgpu {' '.join(map(str, args))}: {p.stderr}"
    return p


@pytest.fixture(scope="session")
def synth_rgbd(tmp_path_factory) -> Path:
    """A small synthetic RGB-D sequence (exact depth, poses and ground-truth mesh)."""
    d = tmp_path_factory.mktemp("synth") / "seq"
    exe = _built("example", "synth_rgbd")
    subprocess.run([str(exe), str(d), "--frames", "12", "--width", "160", "--height", "120"], check=True, capture_output=True)
    return d


@pytest.fixture(scope="session")
def synth_stereo(tmp_path_factory) -> Path:
    """A short synthetic stereo video (left/, right/, camera.txt, poses.txt, gt_mesh.ply)."""
    d = tmp_path_factory.mktemp("synth-stereo") / "room"
    exe = _built("example", "synth_stereo")
    subprocess.run([str(exe), str(d), "--frames", "3", "--width", "160", "--height", "120"], check=True, capture_output=True)
    return d


@pytest.fixture(scope="session")
def sample_pair():
    import drnet_wgpu as dw

    return dw.load_image(SAMPLES / "left.png"), dw.load_image(SAMPLES / "right.png")


def read_pfm(path: Path) -> np.ndarray:
    """A PFM file (grey or colour) as an H x W (x 3) float32 array, top row first."""
    with open(path, "rb") as f:
        kind = f.readline().strip()
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4")
    shape = (h, w, 3) if kind == b"PF" else (h, w)
    return np.flipud(data.reshape(shape)).astype(np.float32)


def rss_bytes() -> int:
    """This process's resident memory now (Linux)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def write_png(path: Path, rgb: np.ndarray) -> None:
    """An H x W x 3 uint8 array as an 8-bit RGB PNG (for tests that need small image files)."""
    import struct
    import zlib

    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].astype(np.uint8).tobytes() for y in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    path.write_bytes(png)
