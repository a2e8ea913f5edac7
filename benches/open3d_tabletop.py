"""The anchor of `benches/fusion.rs`: the same tabletop frames fused by Open3D's CPU
`t.geometry.VoxelBlockGrid` at the same voxel size and truncation, timed per frame, then meshed.

    cargo bench --bench fusion -- --only none --dump FRAMES
    python benches/open3d_tabletop.py FRAMES [--voxel 0.002 --trunc 4 --depth-max 2.0]

Needs `open3d-cpu` and numpy (`pip install open3d-cpu`). Prints ms per frame (allocation,
`compute_unique_block_coordinates`, plus integration), the active blocks a frame, the mesh
time and its size.
"""

import argparse
import pathlib
import time

import numpy as np
import open3d as o3d
import open3d.core as o3c


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("frames", type=pathlib.Path)
    ap.add_argument("--voxel", type=float, default=0.002)
    ap.add_argument("--trunc", type=float, default=4.0, help="truncation in voxels")
    ap.add_argument("--depth-max", type=float, default=2.0)
    ap.add_argument("--budget", type=int, default=65536)
    args = ap.parse_args()

    fx, fy, cx, cy, w, h = np.loadtxt(args.frames / "camera.txt")
    w, h = int(w), int(h)
    poses = np.loadtxt(args.frames / "poses.txt").reshape(-1, 4, 4)
    intrinsic = o3c.Tensor(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64))
    device = o3c.Device("CPU:0")
    vbg = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight", "color"),
        attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
        attr_channels=((1), (1), (3)),
        voxel_size=args.voxel,
        block_resolution=8,
        block_count=args.budget,
        device=device,
    )
    times, blocks = [], []
    for i, t_wc in enumerate(poses):
        depth = np.fromfile(args.frames / f"depth_{i:03}.f32", dtype="<f4").reshape(h, w)
        color = np.fromfile(args.frames / f"color_{i:03}.rgb", dtype=np.uint8).reshape(h, w, 3)
        depth_im = o3d.t.geometry.Image(o3c.Tensor(depth))
        color_im = o3d.t.geometry.Image(o3c.Tensor(color.astype(np.float32) / 255.0))
        extrinsic = o3c.Tensor(np.linalg.inv(t_wc))
        start = time.perf_counter()
        coords = vbg.compute_unique_block_coordinates(
            depth_im, intrinsic, extrinsic, depth_scale=1.0, depth_max=args.depth_max, trunc_voxel_multiplier=args.trunc
        )
        vbg.integrate(coords, depth_im, color_im, intrinsic, extrinsic, 1.0, args.depth_max, args.trunc)
        ms = (time.perf_counter() - start) * 1e3
        if i > 0:
            times.append(ms)
        blocks.append(coords.shape[0])
    print(
        f"Open3D {o3d.__version__} VoxelBlockGrid, {len(poses)} frames {w}x{h}, voxel {args.voxel * 1e3:g} mm, "
        f"truncation {args.trunc:g} voxels: median {np.median(times):.2f} ms/frame (frames 1..), "
        f"{int(np.mean(blocks))} blocks a frame, {vbg.hashmap().size()} blocks in the end"
    )
    start = time.perf_counter()
    mesh = vbg.extract_triangle_mesh()
    ms = (time.perf_counter() - start) * 1e3
    print(f"  extract_triangle_mesh: {ms:.1f} ms, {len(mesh.vertex.positions)} vertices, {len(mesh.triangle.indices)} triangles")


if __name__ == "__main__":
    main()
