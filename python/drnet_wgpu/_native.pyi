"""Types of drnet_wgpu's native module (python/src/*.rs); drnet_wgpu re-exports every name."""

import os
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, TypedDict, Union

import numpy as np
import numpy.typing as npt

__version__: str

PathLike = Union[str, "os.PathLike[str]"]
# an image: H x W x 3 (or H x W grey, H x W x 1/2/4), uint8 (0-255), uint16 (0-65535) or float in [0, 1]
ImageLike = npt.ArrayLike
# 3 x 3 K, (fx, fy, cx, cy), or an object with an intrinsic_matrix (Open3D's PinholeCameraIntrinsic)
IntrinsicsLike = Any
# a 4 x 4 camera-to-world rigid transform
PoseLike = npt.ArrayLike
F32 = npt.NDArray[np.float32]

class DeviceError(RuntimeError):
    """The device failed, was lost, or is missing or unusable (no adapter, a failed self-check)."""

class OutOfDeviceMemory(DeviceError, MemoryError):
    """A run needs more device memory (or a larger texture) than the device gives; raised before any work."""

class InferResult(TypedDict, total=False):
    disparity: F32  # H x W, pixels, left view
    occlusion: F32  # H x W probability (models with refinement)
    depth: F32  # H x W metres, inf where the disparity is not valid (with focal and baseline)
    disparity_right: F32  # H x W (with right_disparity)
    confidence: F32  # H x W in [0, 1], the network's certainty of each disparity (with confidence)
    scale: float  # the scale the network ran at

class Engine:
    """StereoDRNet on one device: disparity, occlusion and depth of rectified stereo pairs."""

    def __init__(
        self,
        weights: Optional[PathLike] = None,
        adapter: Optional[str] = None,
        scale: Union[float, str, None] = None,
        mode_window: Optional[int] = None,
        subpixel: bool = False,
        median: Optional[int] = None,
        max_memory: Optional[int] = None,
        winograd: Optional[str] = None,  # "default", "off", "f2", "f4"
    ) -> None: ...
    def infer(self, left: ImageLike, right: ImageLike, focal: Optional[float] = None, baseline: Optional[float] = None, right_disparity: bool = False, confidence: bool = False) -> InferResult: ...
    def infer_batch(self, lefts: Sequence[ImageLike], rights: Sequence[ImageLike], focal: Optional[float] = None, baseline: Optional[float] = None, confidence: bool = False) -> List[InferResult]: ...
    def info(self) -> Dict[str, Any]: ...

class FrameReport(TypedDict):
    touched: int
    allocated: int
    refused: int  # new blocks over the budget: not fused (a RuntimeWarning says so)
    active: int
    voxels_updated: int
    out_of_range_pixels: int
    overflow: int
    blocks: int

class RaycastMaps(TypedDict):
    depth: F32  # H x W metres, 0 where no surface is hit
    vertices: F32  # H x W x 3 world, NaN where no hit
    normals: F32  # H x W x 3 world
    colors: F32  # H x W x 3 RGB in [0, 1]

class Mesh(TypedDict):
    vertices: F32  # N x 3 metres
    triangles: npt.NDArray[np.uint32]  # M x 3, counter-clockwise seen from outside
    normals: F32  # N x 3 unit
    colors: npt.NDArray[np.uint8]  # N x 3

class Volume:
    """A sparse TSDF volume on the GPU: depth frames with poses in, raycast maps and a mesh out."""

    def __init__(
        self,
        voxel: float = 0.01,
        truncation: Optional[float] = None,
        blocks: int = 65536,
        depth_min: float = 0.1,
        depth_max: float = 4.0,
        weight_cap: float = 64.0,
        adapter: Optional[str] = None,
    ) -> None: ...
    def integrate(self, depth: npt.ArrayLike, intrinsics: IntrinsicsLike, pose: PoseLike, color: Optional[ImageLike] = None, weight: Optional[npt.ArrayLike] = None) -> FrameReport: ...
    def raycast(self, intrinsics: IntrinsicsLike, pose: PoseLike, shape: Optional[Tuple[int, int]] = None) -> RaycastMaps: ...
    def extract_mesh(self, min_weight: float = 0.0) -> Mesh: ...
    def stats(self) -> Dict[str, int]: ...
    def params(self) -> Dict[str, float]: ...

class FrameOutcome(TypedDict, total=False):
    index: int
    timestamp: float
    fused: bool
    pose: Optional[npt.NDArray[np.float64]]  # 4 x 4 camera-to-world, None when skipped
    failure: Optional[str]  # why the frame was skipped (tracking)
    tracking: Dict[str, float]
    fusion: FrameReport
    ms: Dict[str, float]  # load, network, depth, tracking, integrate, raycast

class Reconstruction:
    """drnet-wgpu reconstruct's pipeline: stereo or depth frames, tracked by ICP or posed, fused."""

    def __init__(
        self,
        intrinsics: IntrinsicsLike,
        shape: Tuple[int, int],
        baseline: Optional[float] = None,
        engine: Optional[Engine] = None,
        voxel: float = 0.01,
        truncation: Optional[float] = None,
        blocks: int = 65536,
        depth_min: float = 0.1,
        depth_max: float = 4.0,
        weight_cap: float = 64.0,
        doffs: float = 0.0,
        max_disparity: Optional[float] = None,
        occlusion_threshold: float = 0.5,
        occlusion_mask: bool = True,
        occlusion_weight: bool = True,
        angle_weight: bool = True,
        confidence_threshold: Optional[float] = None,  # None: 0.6 (drnet_wgpu::fusion::depth::STEREO_CONFIDENCE_MASK)
        confidence_mask: bool = True,
        confidence_weight: bool = True,
        lr_check: Optional[float] = None,  # px: the left-right check (off by default)
        color: bool = True,
        constant_velocity: bool = False,
        model_level: int = 1,
    ) -> None: ...
    def add_stereo_frame(self, left: ImageLike, right: ImageLike, timestamp: Optional[float] = None, pose: Optional[PoseLike] = None) -> FrameOutcome: ...
    def add_depth_frame(self, depth: npt.ArrayLike, color: Optional[ImageLike] = None, timestamp: Optional[float] = None, pose: Optional[PoseLike] = None) -> FrameOutcome: ...
    def run(self, folder: PathLike, rgbd: bool = False, use_poses: bool = False, frames: Optional[Sequence[int]] = None, progress: Optional[Callable[[FrameOutcome], Any]] = None) -> List[FrameOutcome]: ...
    def trajectory(self) -> Tuple[List[float], npt.NDArray[np.float64]]: ...
    def frames(self) -> List[FrameOutcome]: ...
    def extract_mesh(self, min_weight: float = 0.0) -> Mesh: ...
    def raycast(self, pose: Optional[PoseLike] = None) -> RaycastMaps: ...

class RgbdSequence:
    """A TUM RGB-D folder as drnet-wgpu fuse reads it."""

    def __init__(self, folder: PathLike, require_poses: bool = True) -> None: ...
    def __len__(self) -> int: ...
    def __getitem__(self, i: int) -> Dict[str, Any]: ...
    @property
    def intrinsics(self) -> npt.NDArray[np.float64]: ...
    @property
    def shape(self) -> Tuple[int, int]: ...

class StereoSequence:
    """A stereo video folder as drnet-wgpu reconstruct reads it."""

    def __init__(self, folder: PathLike) -> None: ...
    def __len__(self) -> int: ...
    def __getitem__(self, i: int) -> Dict[str, Any]: ...
    @property
    def intrinsics(self) -> npt.NDArray[np.float64]: ...
    @property
    def shape(self) -> Tuple[int, int]: ...
    @property
    def baseline(self) -> float: ...
    @property
    def doffs(self) -> float: ...

def load_image(path: PathLike) -> F32: ...
def read_disparity(path: PathLike) -> F32: ...
def write_disparity(path: PathLike, disparity: npt.ArrayLike) -> None: ...
def read_pair_list(path: PathLike) -> List[Tuple[str, str, str]]: ...
def read_ply(path: PathLike) -> Mesh: ...
def write_ply(path: PathLike, mesh: Dict[str, Any], binary: bool = True) -> None: ...
