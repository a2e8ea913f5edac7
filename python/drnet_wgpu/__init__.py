"""drnet_wgpu: StereoDRNet stereo depth and TSDF fusion on any GPU (wgpu), numpy in and out.

    import drnet_wgpu as dw
    engine = dw.Engine()                                  # the default weights, the best adapter
    left, right = dw.load_image("left.png"), dw.load_image("right.png")
    out = engine.infer(left, right, focal=721.5, baseline=0.54)
    out["disparity"], out["occlusion"], out["depth"]      # H x W float32 arrays

Errors: ValueError for bad input (a shape, a dtype, a non-finite or non-rigid pose, a bad
weight file), OSError for a file that cannot be read, DeviceError for the device (none, a failed
self-check, lost), OutOfDeviceMemory (a DeviceError and a MemoryError) for a run too large for
it, raised before any work. The GIL is released while the device works, so threads overlap
their host work with it.
"""

from typing import Any, Dict, Iterable, Optional, Union
import os

from ._native import (
    DeviceError,
    Engine,
    OutOfDeviceMemory,
    Reconstruction,
    RgbdSequence,
    StereoSequence,
    Volume as _Volume,
    __version__,
    load_image,
    read_disparity,
    read_pair_list,
    read_ply,
    write_disparity,
    write_ply,
)

__all__ = [
    "DeviceError",
    "Engine",
    "OutOfDeviceMemory",
    "Reconstruction",
    "RgbdSequence",
    "StereoSequence",
    "Volume",
    "__version__",
    "load_image",
    "mesh_to_open3d",
    "read_disparity",
    "read_pair_list",
    "read_ply",
    "reconstruct",
    "write_disparity",
    "write_ply",
]


def mesh_to_open3d(mesh: Dict[str, Any]) -> Any:
    """A mesh dict (Volume.extract_mesh, read_ply) as an open3d.geometry.TriangleMesh.

    Needs Open3D (pip install open3d, or open3d-cpu); colours become floats in [0, 1].
    """
    try:
        import open3d as o3d
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError("mesh_to_open3d needs Open3D: pip install open3d (or open3d-cpu)") from e
    import numpy as np

    m = o3d.geometry.TriangleMesh()
    m.vertices = o3d.utility.Vector3dVector(np.asarray(mesh["vertices"], dtype=np.float64))
    m.triangles = o3d.utility.Vector3iVector(np.asarray(mesh["triangles"], dtype=np.int32))
    if len(mesh.get("normals", ())) == len(mesh["vertices"]):
        m.vertex_normals = o3d.utility.Vector3dVector(np.asarray(mesh["normals"], dtype=np.float64))
    if len(mesh.get("colors", ())) == len(mesh["vertices"]):
        m.vertex_colors = o3d.utility.Vector3dVector(np.asarray(mesh["colors"], dtype=np.float64) / 255.0)
    return m


class Volume(_Volume):
    __doc__ = _Volume.__doc__

    def to_open3d(self, min_weight: float = 0.0) -> Any:
        """The volume's mesh (extract_mesh) as an open3d.geometry.TriangleMesh (needs Open3D)."""
        return mesh_to_open3d(self.extract_mesh(min_weight))


def reconstruct(
    source: Union[str, "os.PathLike[str]", None] = None,
    *,
    lefts: Optional[Iterable[Any]] = None,
    rights: Optional[Iterable[Any]] = None,
    depths: Optional[Iterable[Any]] = None,
    colors: Optional[Iterable[Any]] = None,
    intrinsics: Any = None,
    baseline: Optional[float] = None,
    poses: Optional[Iterable[Any]] = None,
    timestamps: Optional[Iterable[float]] = None,
    rgbd: bool = False,
    use_poses: bool = False,
    engine: Optional[Engine] = None,
    every: int = 1,
    limit: Optional[int] = None,
    progress: Any = None,
    **params: Any,
) -> Dict[str, Any]:
    """A stereo video (or depth frames) into a mesh and a camera trajectory, as
    `drnet-wgpu reconstruct` makes them.

    Over a folder: source is a stereo video folder (left/, right/, camera.txt or calib.txt,
    optionally poses.txt) or, with rgbd=True, a TUM RGB-D folder. Over arrays: lefts and
    rights (stereo pairs; with baseline) or depths (metres; colors optional), with intrinsics
    (3 x 3 K or (fx, fy, cx, cy)) and optionally poses (4 x 4 camera-to-world) and timestamps.

    The camera is tracked by ICP unless use_poses fuses at the given poses (with poses given
    and tracking on, the first frame's pose starts the trajectory, as the command line does).
    engine: an Engine at a fixed scale (default: Engine(scale=1.0), the command line's); the
    other keywords (voxel, truncation, blocks, depth_min, depth_max, max_disparity,
    occlusion_mask, ...) are Reconstruction's. progress: a callable given each frame's dict.

    Returns a dict: "mesh" (as Volume.extract_mesh), "timestamps" (N) and "trajectory"
    (N x 4 x 4, the fused frames' camera-to-world poses), "frames" (what each frame did:
    "fused", "failure", ...), "reconstruction" (the Reconstruction, to raycast or go on).
    """
    if every < 1:
        raise ValueError("every must be at least 1")
    if (source is not None and not rgbd) or (source is None and depths is None):  # stereo: the network
        engine = Engine(scale=1.0) if engine is None else engine
    if source is not None:
        # a folder: the library's driver (its pose policy, loading and timing)
        folder = os.fspath(source)
        seq: Any = RgbdSequence(folder, require_poses=use_poses) if rgbd else StereoSequence(folder)
        picked = list(range(0, len(seq), every))[:limit]
        if not picked:
            raise ValueError(f"{folder}: no frames to reconstruct")
        if rgbd:
            rec = Reconstruction(seq.intrinsics, seq.shape, **params)
        else:
            params.setdefault("doffs", seq.doffs)
            rec = Reconstruction(seq.intrinsics, seq.shape, baseline=seq.baseline if baseline is None else baseline, engine=engine, **params)
        outcomes = rec.run(folder, rgbd=rgbd, use_poses=use_poses, frames=picked, progress=progress)
    else:
        # arrays: frame by frame, the same pose policy
        if intrinsics is None:
            raise ValueError("reconstruct over arrays needs intrinsics (3 x 3 K or (fx, fy, cx, cy))")
        if depths is not None:
            a = list(depths)
            b = list(colors) if colors is not None else [None] * len(a)
        elif lefts is not None and rights is not None:
            a, b = list(lefts), list(rights)
        else:
            raise ValueError("give a folder, lefts and rights, or depths")
        stereo = depths is None
        if len(a) != len(b):
            raise ValueError(f"{len(a)} frames but {len(b)} {'right images' if stereo else 'colours'}")
        p = list(poses) if poses is not None else [None] * len(a)
        t = list(timestamps) if timestamps is not None else [float(i) for i in range(len(a))]
        if len(p) != len(a) or len(t) != len(a):
            raise ValueError(f"{len(a)} frames, {len(p)} poses and {len(t)} timestamps: give one of each a frame")
        picked = list(range(0, len(a), every))[:limit]
        if not picked:
            raise ValueError("no frames to reconstruct")
        if use_poses and any(p[i] is None for i in picked):
            raise ValueError("use_poses: give a pose for every frame")
        shape = tuple(a[0].shape[:2])
        if stereo:
            rec = Reconstruction(intrinsics, shape, baseline=baseline, engine=engine, **params)
        else:
            rec = Reconstruction(intrinsics, shape, **params)
        outcomes = []
        for n, i in enumerate(picked):
            given = p[i] if (use_poses or n == 0) else None
            add = rec.add_stereo_frame if stereo else rec.add_depth_frame
            o = add(a[i], b[i], timestamp=t[i], pose=given)
            outcomes.append(o)
            if progress is not None:
                progress(o)
    timestamps_out, trajectory = rec.trajectory()
    return {
        "mesh": rec.extract_mesh(),
        "timestamps": timestamps_out,
        "trajectory": trajectory,
        "frames": outcomes,
        "reconstruction": rec,
    }
