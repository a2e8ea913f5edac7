//! The op library: one file per kernel, its WGSL in `shaders/` under the same name.

pub mod conv;
pub mod elementwise;
