//! The StereoDRNet model: config and weight file, the graph (read it beside the paper's
//! tables), the memory plan, and the two executors (GPU kernels, CPU references).

pub mod config;
pub mod cpu;
pub mod gpu;
pub mod graph;
pub mod plan;
pub mod weights;

pub use config::Config;
pub use graph::{Graph, GraphOptions, Network};
pub use weights::WeightFile;

/// ImageNet statistics the network's inputs are normalised with (R4).
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// RGB in [0, 1], interleaved (H x W x 3) -> normalised planar (3 x Hp x Wp), padded
/// bottom/right by edge replication to `hp x wp`.
pub fn prepare_image(rgb: &[f32], h: u32, w: u32, hp: u32, wp: u32) -> Vec<f32> {
    let (h, w, hp, wp) = (h as usize, w as usize, hp as usize, wp as usize);
    let mut out = vec![0.0f32; 3 * hp * wp];
    for c in 0..3 {
        for y in 0..hp {
            let sy = y.min(h - 1);
            for x in 0..wp {
                let sx = x.min(w - 1);
                out[(c * hp + y) * wp + x] = (rgb[(sy * w + sx) * 3 + c] - MEAN[c]) / STD[c];
            }
        }
    }
    out
}

/// Rows `0..h`, columns `0..w` of each channel of a (C x Hp x Wp) map.
pub fn crop(x: &[f32], c: u32, hp: u32, wp: u32, h: u32, w: u32) -> Vec<f32> {
    let mut out = Vec::with_capacity((c * h * w) as usize);
    for ch in 0..c as usize {
        for y in 0..h as usize {
            let start = (ch * hp as usize + y) * wp as usize;
            out.extend_from_slice(&x[start..start + w as usize]);
        }
    }
    out
}
