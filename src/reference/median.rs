//! Joint weighted median by its definition: gather the samples, sort them, walk the
//! cumulative weight (f64) to half the total.

use crate::spec::median::{MedianFilter, SIGMA_COLOR};

/// `disp`: h x w; `rgb`: interleaved RGB in [0, 1] (3 h w). Returns the h x w filtered map:
/// per pixel the smallest sample whose cumulative weight (samples sorted by value) reaches
/// half the total (see `ops::median`).
pub fn weighted_median(disp: &[f32], rgb: &[f32], h: u32, w: u32, filter: MedianFilter) -> Vec<f32> {
    let (h, w) = (h as i64, w as i64);
    let (step, n) = (filter.step() as i64, filter.n() as i64);
    let ic = 1.0 / (2.0 * SIGMA_COLOR * SIGMA_COLOR);
    let ss = filter.sigma_space();
    let is = 1.0 / (2.0 * ss * ss);
    let px = |x: i64, y: i64| -> [f32; 3] {
        let i = ((y * w + x) * 3) as usize;
        [rgb[i], rgb[i + 1], rgb[i + 2]]
    };
    let mut out = vec![0.0f32; (h * w) as usize];
    let mut samples: Vec<(f32, f64)> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let c = px(x, y);
            samples.clear();
            for j in -n..=n {
                for i in -n..=n {
                    let (qx, qy) = (x + step * i, y + step * j);
                    if qx < 0 || qx >= w || qy < 0 || qy >= h {
                        continue;
                    }
                    let q = px(qx, qy);
                    let e2: f32 = (0..3).map(|k| (q[k] - c[k]) * (q[k] - c[k])).sum();
                    let r2 = (step * step * (i * i + j * j)) as f32;
                    let wt = (-(e2 * ic + r2 * is)).exp() as f64;
                    samples.push((disp[(qy * w + qx) as usize], wt));
                }
            }
            samples.sort_by(|a, b| a.0.total_cmp(&b.0));
            let half = 0.5 * samples.iter().map(|s| s.1).sum::<f64>();
            let mut acc = 0.0;
            let mut v = samples[samples.len() - 1].0;
            for &(d, wt) in &samples {
                acc += wt;
                if acc >= half {
                    v = d;
                    break;
                }
            }
            out[(y * w + x) as usize] = v;
        }
    }
    out
}
