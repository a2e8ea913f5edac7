//! The op library: one file per kernel, its WGSL in `shaders/` under the same name.

pub mod conv;
pub mod deconv3d;
pub mod elementwise;
pub mod pool;
pub mod cost_volume;
pub mod cost_conv;
pub mod regression;
pub mod warp;
pub mod image;
pub mod median;
pub mod subpixel;
pub mod winograd;

/// Every shader of the network's ops (validated in every variant by `tests/shaders.rs`).
pub static SHADERS: &[&crate::gpu::Shader] = &[
    &conv::SHADER,
    &cost_volume::SHADER,
    &cost_conv::SHADER,
    &elementwise::SHADER,
    &image::SHADER,
    &median::SHADER,
    &pool::SHADER,
    &regression::SHADER,
    &subpixel::SHADER,
    &warp::SHADER,
    &winograd::SHADER,
];
