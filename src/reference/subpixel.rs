//! Sub-pixel refinement by its definition (see `ops::subpixel`), with f64 window sums.

use crate::spec::subpixel::{GREY, MIN_CURVATURE, MIN_VARIANCE, RADIUS};

/// `disp`: h x w; `left`, `right`: interleaved RGB in [0, 1] (3 h w). Returns the h x w
/// refined map.
pub fn refine(disp: &[f32], left: &[f32], right: &[f32], h: u32, w: u32) -> Vec<f32> {
    let (h, w, r) = (h as i64, w as i64, RADIUS as i64);
    let grey = |img: &[f32], x: i64, y: i64| -> f64 {
        let i = ((y * w + x) * 3) as usize;
        (0..3).map(|k| img[i + k] as f64 * GREY[k] as f64).sum()
    };
    let mut out = disp.to_vec();
    for y in 0..h {
        for x in 0..w {
            let d = disp[(y * w + x) as usize] as f64;
            // the three samples of R at qx - d - o (o = -1, 0, +1), or None when they leave the image
            let samples = |qx: i64, qy: i64| -> Option<[f64; 3]> {
                let xs = qx as f64 - d;
                let x0 = xs.floor();
                if x0 < 1.0 || x0 > (w - 3) as f64 {
                    return None;
                }
                let (x0, f) = (x0 as i64, xs - x0);
                let lin = |a: i64| grey(right, a, qy) * (1.0 - f) + grey(right, a + 1, qy) * f;
                Some([lin(x0 + 1), lin(x0), lin(x0 - 1)])
            };
            if samples(x, y).is_none() {
                continue;
            }
            let (mut n, mut sl, mut sll) = (0.0f64, 0.0f64, 0.0f64);
            let (mut sr, mut srr, mut slr) = ([0.0f64; 3], [0.0f64; 3], [0.0f64; 3]);
            for qy in (y - r).max(0)..=(y + r).min(h - 1) {
                for qx in (x - r).max(0)..=(x + r).min(w - 1) {
                    let Some(s) = samples(qx, qy) else { continue };
                    let l = grey(left, qx, qy);
                    n += 1.0;
                    sl += l;
                    sll += l * l;
                    for o in 0..3 {
                        sr[o] += s[o];
                        srr[o] += s[o] * s[o];
                        slr[o] += l * s[o];
                    }
                }
            }
            let ml = sl / n;
            let vl = sll / n - ml * ml;
            let c: Vec<f64> = (0..3)
                .map(|o| {
                    let mr = sr[o] / n;
                    let vr = srr[o] / n - mr * mr;
                    1.0 - (slr[o] / n - ml * mr) / (vl * vr).max(1e-8).sqrt()
                })
                .collect();
            let den = c[0] - 2.0 * c[1] + c[2];
            if vl > MIN_VARIANCE as f64 && den > MIN_CURVATURE as f64 {
                out[(y * w + x) as usize] = (d + ((c[0] - c[2]) / (2.0 * den)).clamp(-1.0, 1.0)) as f32;
            }
        }
    }
    out
}
