"""Volume and reconstruct against `drnet-wgpu fuse` / `reconstruct` on the synthetic RGB-D
sequence (written by examples/synth_rgbd.rs: exact depth, poses and ground-truth mesh), Open3D
interop, and bad input raising ValueError."""

import json
import os
import warnings

import numpy as np
import pytest

import drnet_wgpu as dw
from conftest import run_cli

VOXEL = 0.01


def fuse_in_python(seq_dir, **kw) -> dw.Volume:
    seq = dw.RgbdSequence(seq_dir)
    vol = dw.Volume(voxel=VOXEL, **kw)
    for i in range(len(seq)):
        f = seq[i]
        r = vol.integrate(f["depth"], seq.intrinsics, f["pose"], color=f["color"])
        assert r["refused"] == 0 and r["active"] > 0
    return vol


def mesh_metrics(cli, mesh_ply, gt_ply, out_json):
    run_cli(cli, "eval-mesh", mesh_ply, gt_ply, "--tau", VOXEL, "--json", out_json)
    m = json.loads(out_json.read_text())
    m.pop("recon", None)
    return m


def test_volume_fuses_the_sequence_as_the_command_line(cli, synth_rgbd, tmp_path):
    out = tmp_path / "cli"
    run_cli(cli, "fuse", synth_rgbd, "--voxel", VOXEL, "--out", out)
    vol = fuse_in_python(synth_rgbd)
    mesh = vol.extract_mesh()
    ref = dw.read_ply(out / "mesh.ply")
    assert len(mesh["triangles"]) > 1000
    for k in ("vertices", "triangles", "normals", "colors"):
        assert mesh[k].shape == ref[k].shape, k
        np.testing.assert_array_equal(mesh[k], ref[k], err_msg=k)
    assert mesh["vertices"].dtype == np.float32 and mesh["triangles"].dtype == np.uint32 and mesh["colors"].dtype == np.uint8
    # the same mesh metrics against the ground truth (the Python mesh written with write_ply)
    dw.write_ply(tmp_path / "py.ply", mesh)
    gt = synth_rgbd / "gt_mesh.ply"
    m_py = mesh_metrics(cli, tmp_path / "py.ply", gt, tmp_path / "py.json")
    m_cli = mesh_metrics(cli, out / "mesh.ply", gt, tmp_path / "cli.json")
    assert m_py == m_cli
    assert m_py["point_to_plane_rmse_m"] < 0.05 and m_py["precision"] > 0.9, m_py
    # a raycast from the last pose sees the surface the sequence saw
    seq = dw.RgbdSequence(synth_rgbd)
    last = seq[len(seq) - 1]
    maps = vol.raycast(seq.intrinsics, last["pose"])
    assert maps["depth"].shape == (120, 160) and maps["vertices"].shape == (120, 160, 3)
    hit = maps["depth"] > 0
    assert hit.mean() > 0.5
    assert np.isfinite(maps["vertices"][hit]).all()
    seen = last["depth"] > 0
    assert np.median(np.abs(maps["depth"][hit & seen] - last["depth"][hit & seen])) < VOXEL
    s = vol.stats()
    assert s["blocks"] > 0 and s["total_bytes"] > s["voxel_bytes"] > 0


def test_to_open3d(synth_rgbd):
    if os.environ.get("CI"):
        import open3d as o3d  # CI installs it: this test must run there
    else:
        o3d = pytest.importorskip("open3d")
    vol = fuse_in_python(synth_rgbd)
    mesh = vol.extract_mesh()
    m = vol.to_open3d()
    assert isinstance(m, o3d.geometry.TriangleMesh)
    np.testing.assert_array_equal(np.asarray(m.triangles), mesh["triangles"].astype(np.int32))
    np.testing.assert_allclose(np.asarray(m.vertices), mesh["vertices"].astype(np.float64))
    np.testing.assert_allclose(np.asarray(m.vertex_colors), mesh["colors"] / 255.0)
    assert m.has_vertex_normals()


def read_tum(path):
    rows = [l.split() for l in open(path) if l.strip() and not l.startswith("#")]
    return np.array([[float(x) for x in r] for r in rows])


def quat_to_matrix(t, q):
    x, y, z, w = np.asarray(q) / np.linalg.norm(q)
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, t
    return m


@pytest.mark.parametrize("use_poses", [True, False])
def test_reconstruct_rgbd_as_the_command_line(cli, synth_rgbd, tmp_path, use_poses):
    out = tmp_path / "cli"
    flags = ["--use-poses"] if use_poses else []
    run_cli(cli, "reconstruct", synth_rgbd, "--rgbd", *flags, "--voxel", VOXEL, "--out", out)
    seen = []
    r = dw.reconstruct(synth_rgbd, rgbd=True, use_poses=use_poses, voxel=VOXEL, progress=seen.append)
    assert len(seen) == len(r["frames"]) == 12
    # the 12 frames span the whole orbit (up to 31 cm between frames): tracked, some are
    # skipped, the same ones as by the command line (its trajectory holds the fused frames)
    fused = [f["fused"] for f in r["frames"]]
    assert all(fused) if use_poses else 3 <= sum(fused) < 12, fused
    for f in r["frames"]:
        assert (f["failure"] is None) == f["fused"]
    ref = dw.read_ply(out / "mesh.ply")
    for k in ("vertices", "triangles", "colors"):
        np.testing.assert_array_equal(r["mesh"][k], ref[k], err_msg=k)
    tum = read_tum(out / "trajectory.txt")
    np.testing.assert_allclose(r["timestamps"], tum[:, 0], atol=1e-6)
    assert r["trajectory"].shape == (sum(fused), 4, 4)
    cli_poses = np.stack([quat_to_matrix(row[1:4], row[4:8]) for row in tum])
    np.testing.assert_allclose(r["trajectory"], cli_poses, atol=1e-5)
    seq = dw.RgbdSequence(synth_rgbd)
    if use_poses:  # fused at the sequence's true poses: those poses exactly
        truth = np.stack([seq[i]["pose"] for i in range(len(seq))])
        assert np.abs(r["trajectory"] - truth).max() < 1e-9
    # over arrays: the same reconstruction
    frames = [seq[i] for i in range(len(seq))]
    a = dw.reconstruct(depths=[f["depth"] for f in frames], colors=[f["color"] for f in frames], intrinsics=seq.intrinsics,
                       poses=[f["pose"] for f in frames], timestamps=[f["timestamp"] for f in frames], use_poses=use_poses, voxel=VOXEL)
    np.testing.assert_array_equal(a["mesh"]["vertices"], r["mesh"]["vertices"])
    np.testing.assert_array_equal(a["trajectory"], r["trajectory"])


def test_reconstruct_stereo_as_the_command_line(cli, synth_stereo, tmp_path):
    """The network's depth and occlusion per frame, fused at the folder's poses."""
    out = tmp_path / "cli"
    run_cli(cli, "reconstruct", synth_stereo, "--use-poses", "--voxel", 0.02, "--out", out)
    r = dw.reconstruct(synth_stereo, use_poses=True, voxel=0.02)
    assert [f["fused"] for f in r["frames"]] == [True] * 3
    assert r["frames"][0]["ms"]["network"] > 0
    ref = dw.read_ply(out / "mesh.ply")
    assert len(ref["triangles"]) > 100
    for k in ("vertices", "triangles", "colors"):
        np.testing.assert_array_equal(r["mesh"][k], ref[k], err_msg=k)
    seq = dw.StereoSequence(synth_stereo)
    np.testing.assert_allclose(r["trajectory"], np.stack([seq[i]["pose"] for i in range(3)]), atol=1e-12)
    # per frame, with the pair as arrays: the same volume
    rec = dw.Reconstruction(seq.intrinsics, seq.shape, baseline=seq.baseline, engine=dw.Engine(scale=1.0), voxel=0.02, doffs=seq.doffs)
    for i in range(3):
        f = seq[i]
        rec.add_stereo_frame(f["left"], f["right"], timestamp=f["timestamp"], pose=f["pose"])
    np.testing.assert_array_equal(rec.extract_mesh()["vertices"], ref["vertices"])
    with pytest.raises(ValueError, match="fixed scale"):
        dw.Reconstruction(seq.intrinsics, seq.shape, baseline=seq.baseline, engine=dw.Engine())
    with pytest.raises(ValueError, match="baseline"):
        dw.Reconstruction(seq.intrinsics, seq.shape, engine=dw.Engine(scale=1.0))
    with pytest.raises(ValueError, match="confidence_threshold"):
        dw.Reconstruction(seq.intrinsics, seq.shape, baseline=seq.baseline, engine=dw.Engine(scale=1.0), confidence_threshold=1.5)
    with pytest.raises(ValueError, match="left-right"):
        dw.Reconstruction(seq.intrinsics, seq.shape, baseline=seq.baseline, engine=dw.Engine(scale=1.0), lr_check=-1.0)


def test_bad_fusion_input_raises_value_error(synth_rgbd):
    seq = dw.RgbdSequence(synth_rgbd)
    f = seq[0]
    k, pose, depth = seq.intrinsics, f["pose"], f["depth"]
    vol = dw.Volume(voxel=VOXEL)
    nan_pose = pose.copy()
    nan_pose[0, 3] = np.nan
    scaled = pose.copy()
    scaled[:3, :3] *= 2
    last_row = pose.copy()
    last_row[3, 0] = 1
    cases = [
        (dict(pose=nan_pose), "not finite"),
        (dict(pose=scaled), "rigid"),
        (dict(pose=last_row), "last row"),
        (dict(pose=pose[:3]), "4 x 4"),
        (dict(depth=depth[..., None]), "H x W"),
        (dict(depth=(depth * 5000).astype(np.uint16)), "uint16"),
        (dict(depth=depth.astype(np.int32)), "dtype"),
        (dict(intrinsics=k[:2]), "3 x 3"),
        (dict(intrinsics=[0, 525, 80, 60]), "positive focal"),
        (dict(color=f["color"][:10]), "color"),
        (dict(weight=np.ones((3, 3), np.float32)), "weight"),
    ]
    for change, what in cases:
        args = dict(depth=depth, intrinsics=k, pose=pose, color=None, weight=None)
        args.update(change)
        with pytest.raises(ValueError, match=what):
            vol.integrate(**args)
    assert vol.stats()["blocks"] == 0  # nothing reached the volume
    for kw, what in [({"voxel": 0}, "voxel size"), ({"truncation": 0.001}, "truncation"), ({"blocks": 0}, "block budget")]:
        with pytest.raises(ValueError, match=what):
            dw.Volume(**kw)
    with pytest.raises(ValueError, match="shape"):
        vol.raycast(k, pose)  # no frame yet: the size is needed
    with pytest.raises(ValueError, match="model_level 3"):
        dw.Reconstruction(k, depth.shape, voxel=VOXEL, model_level=3)
    with pytest.raises(ValueError, match="not a folder"):
        dw.RgbdSequence(synth_rgbd / "missing")
    # a full block budget warns and fuses what fits
    small = dw.Volume(voxel=VOXEL, blocks=8)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        r = small.integrate(depth, k, pose)
    assert r["refused"] > 0 and any("block budget is full" in str(x.message) for x in w)
