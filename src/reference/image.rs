//! Input normalisation / padding and output cropping loops.

use crate::tensor::Shape;

/// Interleaved RGB values in [0, 1] (`3 * w * h`) -> planar (3, H, W):
/// `(v - mean) / std`, the rows / columns past the image replicating its last row / column.
pub fn normalize_pad(rgb: &[f32], h: u32, w: u32, hp: u32, wp: u32, mean: [f32; 3], std: [f32; 3]) -> Vec<f32> {
    let mut out = vec![0.0f32; (3 * hp * wp) as usize];
    for c in 0..3usize {
        for y in 0..hp {
            for x in 0..wp {
                let (sy, sx) = (y.min(h - 1), x.min(w - 1));
                let v = rgb[((sy * w + sx) * 3) as usize + c] as f64;
                out[(c as u32 * hp * wp + y * wp + x) as usize] = ((v - mean[c] as f64) / std[c] as f64) as f32;
            }
        }
    }
    out
}

/// Bytes -> values in [0, 1] (byte / 255).
pub fn u8_to_unit(rgb: &[u8]) -> Vec<f32> {
    rgb.iter().map(|&b| (b as f64 / 255.0) as f32).collect()
}

/// The top-left `h x w` of every channel of `x` (shape `s`, D = 1).
pub fn crop(x: &[f32], s: Shape, h: u32, w: u32) -> Vec<f32> {
    let mut out = Vec::with_capacity((s.c * h * w) as usize);
    for c in 0..s.c {
        for y in 0..h {
            let row = ((c * s.h + y) * s.w) as usize;
            out.extend_from_slice(&x[row..row + w as usize]);
        }
    }
    out
}
