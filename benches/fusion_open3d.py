#!/usr/bin/env python3
"""The Open3D anchor for the fusion: fuse a TUM RGB-D folder with Open3D's
t.geometry.VoxelBlockGrid (CPU) and score its mesh with our metrics, beside ours.

Setup (once):  pip install open3d-cpu numpy      (Debian also needs: apt-get install libusb-1.0-0)
Data:          cargo run --release --example synth_rgbd -- SEQ          (640x480, 120 frames)
Scorer:        cargo build --release   (drnet-wgpu eval-mesh)
Run:           python3 benches/fusion_open3d.py SEQ --voxel 0.002 --truncation 0.008

Open3D gets what our fusion gets: the same depth PNGs and depth scale (camera.txt), the same
intrinsics, the same camera-to-world poses (groundtruth.txt, associated by timestamp within
0.02 s as TUM's associate.py does), depth_max, voxel size and truncation
(trunc_voxel_multiplier = truncation / voxel), on 2 CPU threads (OMP_NUM_THREADS, set before
Open3D loads). Images are read before the clock starts. Printed: ms per frame for block
activation (compute_unique_block_coordinates) and integration, ms to raycast one view of the
fused volume (ray_cast over all its blocks: depth, normal and colour, range_map_down_factor 8,
from the pose of frame --raycast-frame, the median of --raycasts runs), ms to extract the
mesh, the volume's size, and the mesh's figures from our scorer (`drnet-wgpu eval-mesh --json`)
against the folder's gt_mesh.ply. `cargo bench --bench fusion -- --open3d` runs it on the
frames it fuses and prints the ratios.

With --ours-json FILE (the output of `drnet-wgpu fuse SEQ ... --json`) the two are printed
side by side; its mesh is scored the same way (--ours-mesh, else the JSON's mesh.path).
Fields read from it: frames, ms_per_frame.{integrate, raycast}, mesh_ms,
memory.volume_bytes, mesh.path (each optional).
"""

import argparse
import bisect
import json
import os
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("seq", help="TUM RGB-D folder (rgb.txt, depth.txt, groundtruth.txt, camera.txt, gt_mesh.ply)")
    p.add_argument("--voxel", type=float, default=0.002, help="voxel size, metres (default 0.002)")
    p.add_argument("--truncation", type=float, default=None, help="truncation mu, metres (default 4 voxels)")
    p.add_argument("--depth-max", type=float, default=3.0, help="depths past this are not fused, metres (default 3)")
    p.add_argument("--block-resolution", type=int, default=8, help="voxels per block side (default 8, as ours)")
    p.add_argument("--block-count", type=int, default=60000, help="hash map capacity in blocks (default 60000)")
    p.add_argument("--weight-threshold", type=float, default=3.0, help="extract_triangle_mesh's weight threshold (Open3D's default 3)")
    p.add_argument("--round-pixels", action="store_true",
                   help="pass cx + 0.5, cy + 0.5 to Open3D: its integration reads the depth pixel at floor(u), not round(u), "
                        "half a pixel off the pixel-centre convention its own unprojection (and ours) uses; this makes it round")
    p.add_argument("--threads", type=int, default=2, help="OpenMP threads (default 2)")
    p.add_argument("--frames", type=int, default=0, help="fuse only the first N frames (default all)")
    p.add_argument("--raycast-frame", type=int, default=None, help="raycast from this fused frame's pose (default: the last, the view `drnet-wgpu fuse` raycasts)")
    p.add_argument("--raycasts", type=int, default=5, help="raycasts timed, the median reported (default 5; 0: none)")
    p.add_argument("--depth-min", type=float, default=0.1, help="the raycast's nearest depth, metres (default 0.1)")
    p.add_argument("--tau", type=float, default=0.005, help="precision/recall threshold, metres (default 0.005)")
    p.add_argument("--out", default=None, help="Open3D mesh PLY to write (default SEQ/open3d_mesh.ply)")
    p.add_argument("--gt", default=None, help="ground-truth mesh (default SEQ/gt_mesh.ply)")
    p.add_argument("--scorer", default=os.path.join(REPO, "target", "release", "drnet-wgpu"), help="our drnet-wgpu binary (its eval-mesh scores both meshes)")
    p.add_argument("--ours-json", default=None, help="JSON printed by `drnet-wgpu fuse ... --json`, for the side-by-side table")
    p.add_argument("--ours-mesh", default=None, help="our fused mesh (default: mesh.path in --ours-json)")
    p.add_argument("--json", default=None, help="write the figures to this JSON file")
    return p.parse_args()


def read_list(path):
    out = []
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if line:
                tok = line.split()
                out.append((float(tok[0]), tok[1:]))
    return out


def associate(a, b, max_dt=0.02):
    """TUM associate.py: closest pairs first, each timestamp used once; sorted by a."""
    order = sorted(range(len(b)), key=lambda j: (b[j], j))
    sb = [b[j] for j in order]
    cand = []
    for i, ta in enumerate(a):
        k = bisect.bisect_left(sb, ta - max_dt)
        while k < len(sb) and sb[k] <= ta + max_dt:
            cand.append((abs(ta - sb[k]), i, order[k]))
            k += 1
    cand.sort()
    used_a, used_b, out = set(), set(), []
    for _, i, j in cand:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            out.append((i, j))
    return sorted(out)


def read_camera(path):
    cam = {"depth_scale": 5000.0}
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if line:
                k, v = line.replace("=", " ").replace(":", " ").split()[:2]
                cam[k] = float(v)
    return cam


def pose_matrix(np, v):
    tx, ty, tz, qx, qy, qz, qw = v
    n = (qx * qx + qy * qy + qz * qz + qw * qw) ** 0.5
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = [tx, ty, tz]
    return m


def score(scorer, mesh, gt, tau, threads):
    if not os.path.exists(scorer):
        sys.exit(f"error: {scorer} not found; build it with: cargo build --release")
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "metrics.json")
        cmd = [scorer, "eval-mesh", mesh, gt, "--tau", str(tau), "--threads", str(threads), "--json", out]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"error: scoring {mesh} failed: {r.stderr.strip()}")
        with open(out) as f:
            return json.load(f)


def stats(ms):
    s = sorted(ms)
    return {"mean": sum(s) / len(s), "median": s[len(s) // 2], "min": s[0], "max": s[-1]}


def main():
    a = parse_args()
    os.environ["OMP_NUM_THREADS"] = str(a.threads)  # before Open3D is loaded
    import numpy as np
    import open3d as o3d
    import open3d.core as o3c

    trunc = a.truncation if a.truncation is not None else 4.0 * a.voxel
    seq = a.seq
    cam = read_camera(os.path.join(seq, "camera.txt"))
    depth = read_list(os.path.join(seq, "depth.txt"))
    rgb = read_list(os.path.join(seq, "rgb.txt"))
    gt = read_list(os.path.join(seq, "groundtruth.txt"))
    pairs = associate([d[0] for d in depth], [r[0] for r in rgb])
    poses = dict(associate([depth[i][0] for i, _ in pairs], [g[0] for g in gt]))
    frames = [(depth[i][1][0], rgb[j][1][0], pose_matrix(np, [float(v) for v in gt[poses[k]][1]])) for k, (i, j) in enumerate(pairs) if k in poses]
    if a.frames:
        frames = frames[: a.frames]
    if not frames:
        sys.exit("error: no frame has a colour image and a pose")

    shift = 0.5 if a.round_pixels else 0.0
    K = o3c.Tensor([[cam["fx"], 0, cam["cx"] + shift], [0, cam["fy"], cam["cy"] + shift], [0, 0, 1]], o3c.float64)
    images = [(o3d.t.io.read_image(os.path.join(seq, d)), o3d.t.io.read_image(os.path.join(seq, c)), o3c.Tensor(np.linalg.inv(T), o3c.float64)) for d, c, T in frames]
    vbg = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight", "color"),
        attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
        attr_channels=((1), (1), (3)),
        voxel_size=a.voxel,
        block_resolution=a.block_resolution,
        block_count=a.block_count,
        device=o3c.Device("CPU:0"),
    )
    mult = trunc / a.voxel
    act_ms, int_ms, int_cpu_ms = [], [], []
    for depth_img, color_img, extrinsic in images:
        c0 = time.process_time()
        t0 = time.perf_counter()
        coords = vbg.compute_unique_block_coordinates(depth_img, K, extrinsic, cam["depth_scale"], a.depth_max, mult)
        t1 = time.perf_counter()
        vbg.integrate(coords, depth_img, color_img, K, K, extrinsic, cam["depth_scale"], a.depth_max, mult)
        t2 = time.perf_counter()
        act_ms.append(1e3 * (t1 - t0))
        int_ms.append(1e3 * (t2 - t1))
        int_cpu_ms.append(1e3 * (time.process_time() - c0))
    ray_ms, ray_cpu_ms, ray_hits = [], [], None
    if a.raycasts > 0:
        ri = a.raycast_frame if a.raycast_frame is not None else len(images) - 1
        ri = min(max(ri, 0), len(images) - 1)
        keys = vbg.hashmap().key_tensor()
        for _ in range(a.raycasts + 1):
            c0 = time.process_time()
            t0 = time.perf_counter()
            r = vbg.ray_cast(keys, K, images[ri][2], int(cam["width"]), int(cam["height"]), ["depth", "normal", "color"],
                             cam["depth_scale"], a.depth_min, a.depth_max, a.weight_threshold, mult, 8)
            ray_ms.append(1e3 * (time.perf_counter() - t0))
            ray_cpu_ms.append(1e3 * (time.process_time() - c0))
        ray_ms, ray_cpu_ms = ray_ms[1:], ray_cpu_ms[1:]  # the first run warms up
        ray_hits = int((r["depth"].numpy() > 0).sum())
    t0 = time.perf_counter()
    mesh = vbg.extract_triangle_mesh(weight_threshold=a.weight_threshold)
    mesh_ms = 1e3 * (time.perf_counter() - t0)
    out = a.out or os.path.join(seq, "open3d_mesh.ply")
    o3d.io.write_triangle_mesh(out, mesh.to_legacy(), write_ascii=False)
    blocks = vbg.hashmap().size()
    voxel_bytes = (1 + 1 + 3) * 4
    total = [x + y for x, y in zip(act_ms, int_ms)]
    o3d_fig = {
        "open3d": o3d.__version__,
        "frames": len(images),
        "width": int(cam["width"]),
        "height": int(cam["height"]),
        "voxel_m": a.voxel,
        "truncation_m": trunc,
        "depth_max_m": a.depth_max,
        "block_resolution": a.block_resolution,
        "threads": a.threads,
        "weight_threshold": a.weight_threshold,
        "round_pixels": a.round_pixels,
        "ms_per_frame": {"activate": stats(act_ms), "integrate": stats(int_ms), "total": stats(total)},
        # CPU time of the process (both threads), for a machine where other jobs share the cores
        "cpu_ms_per_frame": stats(int_cpu_ms[1:] or int_cpu_ms),
        "first_frame_ms": total[0],
        "raycast_ms": stats(ray_ms) if ray_ms else None,
        "raycast_cpu_ms": stats(ray_cpu_ms) if ray_cpu_ms else None,
        "raycast_hits": ray_hits,
        "mesh_ms": mesh_ms,
        "blocks": blocks,
        "volume_bytes": blocks * a.block_resolution ** 3 * voxel_bytes,
        "mesh": {"path": out, "vertices": len(mesh.vertex.positions), "triangles": len(mesh.triangle.indices)},
    }
    gt_path = a.gt or os.path.join(seq, "gt_mesh.ply")
    o3d_fig["metrics"] = score(a.scorer, out, gt_path, a.tau, a.threads)

    ours = None
    if a.ours_json:
        with open(a.ours_json) as f:
            ours = json.load(f)
        ours_mesh = a.ours_mesh or (ours.get("mesh") or {}).get("path")
        if ours_mesh:
            ours["metrics"] = score(a.scorer, ours_mesh, gt_path, a.tau, a.threads)

    # ---- report
    f = o3d_fig
    print(f"{seq}: {f['frames']} frames {f['width']}x{f['height']}, voxel {1e3 * a.voxel:g} mm, truncation {1e3 * trunc:g} mm, "
          f"depth max {a.depth_max:g} m, {a.threads} threads, Open3D {f['open3d']} VoxelBlockGrid ({a.block_resolution}^3 blocks"
          f"{', --round-pixels' if a.round_pixels else ''})")
    for k in ("activate", "integrate", "total"):
        s = f["ms_per_frame"][k]
        print(f"  {k:<10} ms/frame  mean {s['mean']:7.2f}  median {s['median']:7.2f}  min {s['min']:7.2f}  max {s['max']:7.2f}")
    print(f"  total      CPU-ms/frame median {f['cpu_ms_per_frame']['median']:7.2f} (both threads; frames after the first)")
    if f["raycast_ms"]:
        s = f["raycast_ms"]
        print(f"  raycast ms  median {s['median']:7.2f}  min {s['min']:7.2f}  max {s['max']:7.2f}; CPU-ms median "
              f"{f['raycast_cpu_ms']['median']:7.2f} ({ray_hits} pixels hit)")
    print(f"  first frame {f['first_frame_ms']:.1f} ms; mesh extraction {mesh_ms:.1f} ms "
          f"({f['mesh']['vertices']} vertices, {f['mesh']['triangles']} triangles, weight >= {a.weight_threshold:g})")
    print(f"  volume: {blocks} blocks, {f['volume_bytes'] / 2**20:.1f} MiB of voxels (tsdf, weight, rgb as f32)")

    def row(name, o3d_v, ours_v, fmt, ratio=False):
        o = fmt(o3d_v) if o3d_v is not None else "-"
        u = fmt(ours_v) if ours_v is not None else "-"
        r = f"{ours_v / o3d_v:.2f}x" if ratio and o3d_v and ours_v is not None else ""
        print(f"  {name:<36} {o:>14} {u:>16} {r:>14}")

    m, um = f["metrics"], (ours or {}).get("metrics", {})
    def g(d, *ks):
        return _dig(d, ks)

    ours_vol = g(ours, "memory", "volume_bytes")
    ours_mesh_ms = g(ours, "mesh_ms") if g(ours, "mesh_ms") is not None else g(ours, "ms_per_frame", "mesh")
    print(f"\n  {'':<36} {'Open3D':>14} {'drnet-wgpu':>16} {'drnet / Open3D':>14}")
    # both with block allocation; ours is fuse's median a frame
    row("integrate ms/frame (mean / median)", f["ms_per_frame"]["total"]["mean"], g(ours, "ms_per_frame", "integrate"), lambda v: f"{v:.2f}", True)
    row("raycast ms (median)", (f["raycast_ms"] or {}).get("median"), g(ours, "ms_per_frame", "raycast"), lambda v: f"{v:.2f}", True)
    row("mesh ms", mesh_ms, ours_mesh_ms, lambda v: f"{v:.1f}", True)
    row("volume MiB", f["volume_bytes"] / 2**20, _scale(ours_vol, 2**-20), lambda v: f"{v:.1f}")
    row("point-to-plane RMSE mm", m["point_to_plane_rmse_m"] * 1e3, _scale(um.get("point_to_plane_rmse_m"), 1e3), lambda v: f"{v:.3f}")
    row("accuracy mm", m["accuracy_m"] * 1e3, _scale(um.get("accuracy_m"), 1e3), lambda v: f"{v:.3f}")
    row("completeness mm", m["completeness_m"] * 1e3, _scale(um.get("completeness_m"), 1e3), lambda v: f"{v:.3f}")
    t = f"@ {1e3 * a.tau:g} mm"
    row(f"precision {t}", m["precision"] * 100, _scale(um.get("precision"), 100), lambda v: f"{v:.2f} %")
    row(f"recall {t}", m["recall"] * 100, _scale(um.get("recall"), 100), lambda v: f"{v:.2f} %")
    row(f"F-score {t}", m["f_score"] * 100, _scale(um.get("f_score"), 100), lambda v: f"{v:.2f} %")
    print(f"  (metrics: {m['recon_samples']} / {m['gt_samples']} samples, {m['samples_per_m2']:.0f} per m^2, seed {m['seed']}, against {gt_path})")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"open3d": o3d_fig, "ours": ours}, fh, indent=2)


def _dig(d, ks):
    for k in ks:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _scale(v, s):
    return None if v is None else v * s


if __name__ == "__main__":
    main()
