//! The plain CPU reference of the sparse TSDF volume: the oracle the GPU kernels are tested
//! against, and the CPU path of the fusion (its marching cubes is the shipped CPU mesher).
//!
//! Everything here is deterministic and in f32 arithmetic, evaluated in the order written,
//! so that a GPU kernel can mirror it line for line (`docs/fusion.md` states the formulas):
//! * [`Volume`] ([`volume`]): a hash map from block coordinates to dense
//!   [`BLOCK`](crate::fusion::BLOCK)^3 blocks of [`Voxel`]s (normalised TSDF, weight, RGB),
//!   with the block budget of [`TsdfParams`](crate::fusion::TsdfParams).
//! * [`integrate`]: per frame, block allocation over each pixel's truncation band, then the
//!   projective TSDF update of every voxel of the blocks the frame touches.
//! * [`raycast`]: trilinear sampling and the raycast of depth, vertex and normal maps (its doc
//!   comment fixes the marching rule), and a shaded preview.
//! * [`marching_cubes`]: an indexed mesh with shared vertices.
//!
//! Poses enter as f32 4x4 matrices ([`Pose::matrix_f32`](crate::fusion::Pose::matrix_f32),
//! `T_cw` inverted in f64 first) and are applied by [`transform`]; intrinsics are rounded to
//! f32 by [`Camera32`].

pub mod integrate;
pub mod marching_cubes;
pub mod mc_tables;
pub mod raycast;
pub mod volume;

pub use integrate::{allocate, integrate, AllocationReport, DepthFrame, IntegrationReport};
pub use marching_cubes::{marching_cubes, MeshParams};
pub use raycast::{preview, raycast, write_preview_png, PreviewMode, RaycastMaps};
pub use volume::{Block, Volume, Voxel};

use crate::fusion::Intrinsics;

/// A row-major 4x4 f32 rigid transform (last row `0 0 0 1`, never read).
pub type Mat4 = [[f32; 4]; 4];

/// `m * (p, 1)`, each row evaluated as `((m0 * x + m1 * y) + m2 * z) + m3`.
#[inline]
pub fn transform(m: &Mat4, p: [f32; 3]) -> [f32; 3] {
    let row = |r: &[f32; 4]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3];
    [row(&m[0]), row(&m[1]), row(&m[2])]
}

/// The rotation part of `m` applied to a direction, `(m0 * x + m1 * y) + m2 * z` per row.
#[inline]
pub fn rotate(m: &Mat4, d: [f32; 3]) -> [f32; 3] {
    let row = |r: &[f32; 4]| r[0] * d[0] + r[1] * d[1] + r[2] * d[2];
    [row(&m[0]), row(&m[1]), row(&m[2])]
}

/// Intrinsics rounded to f32, the form the kernels use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera32 {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: usize,
    pub height: usize,
}

impl From<&Intrinsics> for Camera32 {
    fn from(k: &Intrinsics) -> Self {
        Camera32 {
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
            width: k.width as usize,
            height: k.height as usize,
        }
    }
}

impl Camera32 {
    /// The un-normalised camera ray of pixel `(u, v)` (continuous coordinates, pixel centres at
    /// integers): `((u - cx) / fx, (v - cy) / fy, 1)`.
    #[inline]
    pub fn ray(&self, u: f32, v: f32) -> [f32; 3] {
        [(u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0]
    }
}

/// The voxel lattice point `g * voxel_size` (each axis `g as f32 * v`).
#[inline]
pub fn voxel_position(g: [i32; 3], voxel_size: f32) -> [f32; 3] {
    [g[0] as f32 * voxel_size, g[1] as f32 * voxel_size, g[2] as f32 * voxel_size]
}
