//! Average pooling loops, f64 accumulation.

use crate::spec::Shape;

/// `AvgPool2d(k, stride 1, padding k / 2, count_include_pad=False)` on every (c, d) plane:
/// the mean over the in-image pixels of the k x k window centred on each pixel.
pub fn avg_pool(x: &[f32], s: Shape, k: u32) -> Vec<f32> {
    let r = (k / 2) as i64;
    let (h, w) = (s.h as i64, s.w as i64);
    let mut out = vec![0.0f32; s.numel()];
    for plane in 0..(s.c * s.d) as usize {
        let base = plane * (h * w) as usize;
        for y in 0..h {
            for xo in 0..w {
                let (mut sum, mut n) = (0.0f64, 0u32);
                for yi in y - r..=y + r {
                    for xi in xo - r..=xo + r {
                        if yi >= 0 && yi < h && xi >= 0 && xi < w {
                            sum += x[base + (yi * w + xi) as usize] as f64;
                            n += 1;
                        }
                    }
                }
                out[base + (y * w + xo) as usize] = (sum / n as f64) as f32;
            }
        }
    }
    out
}

/// The mean of each channel of a 2D map, broadcast back to H x W.
pub fn global_avg_pool(x: &[f32], s: Shape) -> Vec<f32> {
    let hw = (s.d * s.h * s.w) as usize;
    let mut out = vec![0.0f32; s.numel()];
    for c in 0..s.c as usize {
        let m = x[c * hw..][..hw].iter().map(|&v| v as f64).sum::<f64>() / hw as f64;
        out[c * hw..][..hw].fill(m as f32);
    }
    out
}
