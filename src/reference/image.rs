//! Input normalisation / padding, resizing and output cropping loops.

use crate::spec::Shape;

/// The taps of one output sample when resizing `m` samples to `n` along an axis: output `x`
/// sits at source position `c = (x + 0.5) m / n - 0.5` and takes the samples `i` with
/// `|i - c| < r`, `r = max(1, m / n)`, weighted `1 - |i - c| / r` (a triangle filter), the
/// indices clamped to `0..m`. Returns (index, weight) pairs, weights not yet normalised.
fn taps(x: u32, n: u32, m: u32) -> Vec<(usize, f64)> {
    let r = (m as f64 / n as f64).max(1.0);
    let c = (x as f64 + 0.5) * m as f64 / n as f64 - 0.5;
    let (first, last) = ((c - r).floor() as i64 + 1, (c + r).ceil() as i64 - 1);
    (first..=last).map(|i| (i.clamp(0, m as i64 - 1) as usize, (1.0 - (i as f64 - c).abs() / r).max(0.0))).collect()
}

/// Interleaved `h x w x c` values resized to `oh x ow` (separable triangle filter, weights
/// normalised: linear interpolation when enlarging, antialiased when shrinking; equal sizes
/// copy). What the engine does to the images and maps when it runs the network at a scale.
pub fn resize(x: &[f32], c: usize, h: u32, w: u32, oh: u32, ow: u32) -> Vec<f32> {
    let (ty, tx): (Vec<_>, Vec<_>) = ((0..oh).map(|y| taps(y, oh, h)).collect(), (0..ow).map(|x| taps(x, ow, w)).collect());
    let mut out = vec![0.0f32; oh as usize * ow as usize * c];
    for (y, wy) in ty.iter().enumerate() {
        for (xo, wx) in tx.iter().enumerate() {
            for ch in 0..c {
                let (mut sum, mut wsum) = (0.0f64, 0.0f64);
                for &(sy, a) in wy {
                    for &(sx, b) in wx {
                        sum += a * b * x[(sy * w as usize + sx) * c + ch] as f64;
                        wsum += a * b;
                    }
                }
                out[(y * ow as usize + xo) * c + ch] = (sum / wsum) as f32;
            }
        }
    }
    out
}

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
