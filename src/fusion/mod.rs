//! Volumetric fusion (KinectFusion-style): depth frames with camera poses into a sparse TSDF
//! volume, raycast views of it, and a triangle mesh out.
//!
//! Conventions (fixed for the whole subsystem; see also `docs/fusion.md` once written):
//! * Camera frame: x right, y down, z forward (OpenCV). A pixel `(u, v)` (column, row) has its
//!   centre at integer coordinates, so the ray of pixel `(u, v)` is
//!   `((u - cx) / fx, (v - cy) / fy, 1)`. Depth is metres along z.
//! * A [`Pose`] is camera-to-world (`T_wc`), metres. Trajectories are TUM files
//!   (`timestamp tx ty tz qx qy qz qw`).
//! * The volume's voxel lattice: voxel `g` (integer coordinates) sits at world point
//!   `g * voxel_size`. Voxels are grouped in blocks of [`BLOCK`]^3; block `k = floor(g / BLOCK)`
//!   (component-wise floor division), local index `l = g - BLOCK * k`, linear
//!   `l.x + BLOCK * (l.y + BLOCK * l.z)`.
//! * A voxel holds a truncated signed distance normalised by the truncation `mu` (in
//!   [-1, 1], positive in front of the surface, i.e. towards the camera), a weight and a colour.

pub mod camera;
pub mod geom;
pub mod metrics;
pub mod reconstruction;
pub mod reference;
pub mod rgbd;
pub mod sequence;
pub mod stereo;
pub mod synthetic;
pub mod tracking;
pub mod trajectory;
pub mod volume;

pub use crate::io::Mesh;
pub use reconstruction::{FrameOutcome, Reconstruction, ReconstructionParams};
pub use volume::{DeviceFrame, FrameReport, RaycastView, Volume, VolumeStats};

/// Every shader of the fusion volume (validated in every variant by `tests/shaders.rs`).
pub static SHADERS: &[&crate::gpu::Shader] = &[&volume::INTEGRATE_SHADER, &volume::RAYCAST_SHADER, &tracking::ICP_SHADER, &stereo::STEREO_SHADER];

use crate::error::{Error, Result};

/// Voxels per block side.
pub const BLOCK: i32 = 8;
/// Voxels per block.
pub const BLOCK_VOXELS: usize = (BLOCK * BLOCK * BLOCK) as usize;

/// Pinhole intrinsics of a depth (and registered colour) image, in pixels of that image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// Checks the values are usable (finite, positive focal lengths and size).
    pub fn validate(&self) -> Result<()> {
        let ok = [self.fx, self.fy, self.cx, self.cy].iter().all(|v| v.is_finite()) && self.fx > 0.0 && self.fy > 0.0;
        if !ok || self.width == 0 || self.height == 0 {
            return Err(Error::InvalidArgument(format!(
                "camera intrinsics fx {} fy {} cx {} cy {} size {}x{}: need finite values, positive focal lengths and size",
                self.fx, self.fy, self.cx, self.cy, self.width, self.height
            )));
        }
        Ok(())
    }

    /// The camera-frame point at depth `z` on the ray of pixel `(u, v)`.
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        [(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z]
    }

    /// The pixel a camera-frame point projects to (continuous coordinates), if in front.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        (p[2] > 0.0).then(|| [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }
}

/// A rigid transform, camera-to-world for camera poses: `x_world = r * x_cam + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation, row-major.
    pub r: [[f64; 3]; 3],
    /// Translation (metres).
    pub t: [f64; 3],
}

impl Default for Pose {
    fn default() -> Self {
        Pose::IDENTITY
    }
}

impl Pose {
    pub const IDENTITY: Pose = Pose { r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], t: [0.0; 3] };

    /// From a unit quaternion `(qx, qy, qz, qw)` (normalised here) and a translation, as in
    /// TUM trajectory files. Fails on non-finite values or a zero quaternion.
    pub fn from_quaternion(t: [f64; 3], q: [f64; 4]) -> Result<Pose> {
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if !(n.is_finite() && n > 1e-12 && t.iter().all(|v| v.is_finite())) {
            return Err(Error::InvalidArgument(format!("pose t {t:?} q {q:?}: need finite values and a non-zero quaternion")));
        }
        let [x, y, z, w] = [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
        let r = [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ];
        Ok(Pose { r, t })
    }

    /// The unit quaternion `(qx, qy, qz, qw)` of the rotation, `qw >= 0`.
    pub fn quaternion(&self) -> [f64; 4] {
        let r = &self.r;
        let tr = r[0][0] + r[1][1] + r[2][2];
        let q = if tr > 0.0 {
            let s = (tr + 1.0).sqrt() * 2.0;
            [(r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s, 0.25 * s]
        } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
            let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
            [0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s, (r[2][1] - r[1][2]) / s]
        } else if r[1][1] > r[2][2] {
            let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
            [(r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s, (r[0][2] - r[2][0]) / s]
        } else {
            let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
            [(r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s, (r[1][0] - r[0][1]) / s]
        };
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
        [sign * q[0] / n, sign * q[1] / n, sign * q[2] / n, sign * q[3] / n]
    }

    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }

    /// The rotation applied to a direction.
    pub fn rotate(&self, d: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * d[0] + r[0][1] * d[1] + r[0][2] * d[2],
            r[1][0] * d[0] + r[1][1] * d[1] + r[1][2] * d[2],
            r[2][0] * d[0] + r[2][1] * d[1] + r[2][2] * d[2],
        ]
    }

    pub fn inverse(&self) -> Pose {
        let r = &self.r;
        let rt = [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]];
        let inv = Pose { r: rt, t: [0.0; 3] };
        let t = inv.rotate(self.t);
        Pose { r: rt, t: [-t[0], -t[1], -t[2]] }
    }

    /// `self * other` (apply `other` first).
    pub fn compose(&self, other: &Pose) -> Pose {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.r[i][k] * other.r[k][j]).sum();
            }
        }
        Pose { r, t: self.apply(other.t) }
    }

    /// The 4x4 matrix, row-major.
    pub fn matrix(&self) -> [[f64; 4]; 4] {
        let r = &self.r;
        [
            [r[0][0], r[0][1], r[0][2], self.t[0]],
            [r[1][0], r[1][1], r[1][2], self.t[1]],
            [r[2][0], r[2][1], r[2][2], self.t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// The 4x4 matrix, row-major, each element rounded to f32: the form every f32 kernel of
    /// the volume (CPU reference and GPU) applies a pose in. `T_cw` is `inverse()` (in f64)
    /// then this, so both directions are rounded once.
    pub fn matrix_f32(&self) -> [[f32; 4]; 4] {
        self.matrix().map(|row| row.map(|v| v as f32))
    }

    /// Fails when a value is not finite or the rotation is not orthonormal (within 1e-6).
    pub fn validate(&self) -> Result<()> {
        let finite = self.r.iter().flatten().chain(&self.t).all(|v| v.is_finite());
        let rrt = self.compose(&Pose { r: self.inverse().r, t: [0.0; 3] }).r;
        let ortho = (0..3).all(|i| (0..3).all(|j| (rrt[i][j] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-6));
        if !finite || !ortho {
            return Err(Error::InvalidArgument(format!("pose {:?}: not a finite rigid transform", self.matrix())));
        }
        Ok(())
    }
}

/// Parameters of a TSDF volume and its integration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TsdfParams {
    /// Voxel edge in metres.
    pub voxel_size: f32,
    /// Truncation distance `mu` in metres (a few voxels).
    pub truncation: f32,
    /// Depths outside `[depth_min, depth_max]` (metres) are not fused.
    pub depth_min: f32,
    pub depth_max: f32,
    /// Cap of the running weight (the model can still change after this many observations).
    pub weight_cap: f32,
    /// Most blocks the volume holds.
    pub block_budget: u32,
}

impl Default for TsdfParams {
    fn default() -> Self {
        TsdfParams { voxel_size: 0.01, truncation: 0.04, depth_min: 0.1, depth_max: 4.0, weight_cap: 64.0, block_budget: 1 << 16 }
    }
}

impl TsdfParams {
    /// Checks the values are usable.
    pub fn validate(&self) -> Result<()> {
        let p = self;
        let fin = [p.voxel_size, p.truncation, p.depth_min, p.depth_max, p.weight_cap].iter().all(|v| v.is_finite());
        if !fin || p.voxel_size <= 0.0 || p.truncation < p.voxel_size || p.depth_min < 0.0 || p.depth_max <= p.depth_min
            || p.weight_cap <= 0.0 || p.block_budget == 0
        {
            return Err(Error::InvalidArgument(format!(
                "TSDF parameters {p:?}: need voxel size > 0, truncation >= voxel size, 0 <= depth min < depth max, weight cap > 0, block budget > 0"
            )));
        }
        Ok(())
    }
}

/// Block coordinates of voxel `g`.
pub fn block_of(g: [i32; 3]) -> [i32; 3] {
    [g[0].div_euclid(BLOCK), g[1].div_euclid(BLOCK), g[2].div_euclid(BLOCK)]
}
