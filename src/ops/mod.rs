//! The op library: one file per kernel, its WGSL in `shaders/` under the same name.

pub mod batchnorm;
pub mod conv;
pub mod deconv3d;
pub mod elementwise;
pub mod pool;
pub mod cost_volume;
pub mod regression;
pub mod warp;
pub mod image;
pub mod median;
pub mod subpixel;
