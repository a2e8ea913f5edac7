//! Horizontal warp loop (the reference model's `warp`).

use crate::spec::Shape;

/// `x`: (C, 1, H, W) of shape `s`; `disp`: (1, 1, H, W). Returns X sampled at
/// (y, x - disp(y, x)), bilinear in x, sample position clamped to [0, W - 1].
pub fn warp(x: &[f32], s: Shape, disp: &[f32]) -> Vec<f32> {
    let (h, w) = (s.h as usize, s.w as usize);
    let mut out = vec![0.0f32; s.numel()];
    for c in 0..s.c as usize {
        for y in 0..h {
            for xo in 0..w {
                // the model computes in f32: arange(w) - disp, clamp, floor
                let xs = (xo as f32 - disp[y * w + xo]).clamp(0.0, (w - 1) as f32);
                let x0 = xs.floor();
                let f = (xs - x0) as f64;
                let x0 = x0 as usize;
                let x1 = (x0 + 1).min(w - 1);
                let row = &x[(c * h + y) * w..][..w];
                out[(c * h + y) * w + xo] = ((1.0 - f) * row[x0] as f64 + f * row[x1] as f64) as f32;
            }
        }
    }
    out
}
