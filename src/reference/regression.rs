//! Disparity regression the direct way: materialise the trilinearly upsampled volume (per
//! pixel), softmax of -cost over d in f64, expectation (over the mode window, for
//! `Regression::ModeWindow`).

use crate::spec::Regression;
use crate::spec::Shape;

/// One axis of `F.interpolate(..., align_corners=False)`: (i0, i1, weight of i1) for output
/// index `i` of `n_out` from `n_in`.
pub fn lerp_index(i: u32, n_in: u32, n_out: u32) -> (usize, usize, f64) {
    let src = (((i as f64) + 0.5) * (n_in as f64 / n_out as f64) - 0.5).max(0.0);
    let i0 = (src.floor() as u32).min(n_in - 1);
    let i1 = (i0 + 1).min(n_in - 1);
    (i0 as usize, i1 as usize, src - i0 as f64)
}

/// `cost`: (C, P, h, w) of shape `s`. Returns (C, 1, H, W):
/// `sum_d d * softmax_d(-up(cost))` with `up` the trilinear upsampling to `maxdisp x H x W`,
/// `d` over `0..maxdisp` or the mode window of `how`.
pub fn regression(cost: &[f32], s: Shape, maxdisp: u32, h_out: u32, w_out: u32, how: Regression) -> Vec<f32> {
    regression_with_confidence(cost, s, maxdisp, h_out, w_out, how, 0.0).0
}

/// [`regression`] and each answer's confidence ([`crate::spec::confidence_weight`]): the mass
/// of the full softmax over `0..maxdisp` near `d^`, the answer, within `radius`.
pub fn regression_with_confidence(cost: &[f32], s: Shape, maxdisp: u32, h_out: u32, w_out: u32, how: Regression, radius: f32) -> (Vec<f32>, Vec<f32>) {
    let (p, h, w) = (s.d as usize, s.h as usize, s.w as usize);
    let at = |c: usize, k: usize, y: usize, x: usize| cost[((c * p + k) * h + y) * w + x] as f64;
    let mut out = vec![0.0f32; (s.c * h_out * w_out) as usize];
    let mut conf = vec![0.0f32; out.len()];
    let mut v = vec![0.0f64; maxdisp as usize];
    for c in 0..s.c as usize {
        for yo in 0..h_out {
            let (y0, y1, ly) = lerp_index(yo, s.h, h_out);
            for xo in 0..w_out {
                let (x0, x1, lx) = lerp_index(xo, s.w, w_out);
                // bilinear value of plane k at the pixel
                let node = |k: usize| {
                    let mut acc = 0.0;
                    for (y, wy) in [(y0, 1.0 - ly), (y1, ly)] {
                        for (x, wx) in [(x0, 1.0 - lx), (x1, lx)] {
                            acc += wy * wx * at(c, k, y, x);
                        }
                    }
                    acc
                };
                for d in 0..maxdisp {
                    // linear in d; exactly node(k0) where the index is clamped (k1 == k0), so
                    // the clamped samples at either end tie exactly (the mode is the first)
                    let (k0, k1, lk) = lerp_index(d, s.d, maxdisp);
                    let c0 = node(k0);
                    v[d as usize] = -(c0 + lk * (node(k1) - c0));
                }
                // the first largest sample
                let mode = (0..v.len()).fold(0, |b, d| if v[d] > v[b] { d } else { b });
                let m = v[mode];
                let window = match how {
                    Regression::SoftArgmax => 0..v.len(),
                    Regression::ModeWindow { radius } => {
                        mode.saturating_sub(radius as usize)..(mode + radius as usize + 1).min(v.len())
                    }
                };
                let (mut sum, mut ex) = (0.0, 0.0);
                for (d, a) in v.iter().enumerate().take(window.end).skip(window.start) {
                    let e = (a - m).exp();
                    sum += e;
                    ex += d as f64 * e;
                }
                let answer = ex / sum;
                let i = ((c as u32 * h_out + yo) * w_out + xo) as usize;
                out[i] = answer as f32;
                if radius > 0.0 {
                    let (mut all, mut near) = (0.0, 0.0);
                    for (d, a) in v.iter().enumerate() {
                        let e = (a - m).exp();
                        all += e;
                        near += e * crate::spec::regression::confidence_weight(d as f64 - answer, radius as f64);
                    }
                    conf[i] = (near / all) as f32;
                }
            }
        }
    }
    (out, conf)
}
