//! The CPU version of the stereo depth kernels ([`crate::fusion::stereo`]): the same f32
//! expressions in the same order (the rule: [`crate::fusion::depth`]).

use crate::fusion::camera::{Camera32, Intrinsics};
use crate::fusion::depth::DepthParams;
use crate::fusion::stereo::NetworkMaps;

/// The left-right check of pixel `i` with disparity `d` in rows of `w` (the rule:
/// [`crate::fusion::depth`]; `metrics::lr_discrepancy`'s in f32).
fn lr_consistent(right: &[f32], w: usize, i: usize, d: f32, threshold: f32) -> bool {
    let xr = (i % w) as f32 - d;
    if !(xr >= 0.0 && xr <= (w - 1) as f32) {
        return false;
    }
    let x0 = xr.floor() as usize;
    let x1 = (x0 + 1).min(w - 1);
    let t = xr - x0 as f32;
    let row = i - i % w;
    let v = right[row + x0] * (1.0 - t) + right[row + x1] * t;
    (d - v).abs() <= threshold
}

/// Depth from disparity (see the module documentation); the occlusion, the confidence and the
/// right view's disparity are read only with their masks (absent: every pixel masked).
pub fn depth(maps: &NetworkMaps<'_>, k: &Intrinsics, p: &DepthParams) -> Vec<f32> {
    let NetworkMaps { disparity, occlusion, confidence, disparity_right } = *maps;
    let (fb, doffs, maxd, thr) = (p.focal_baseline(k), p.doffs as f32, p.max_disparity, p.occlusion_mask.unwrap_or(1.0));
    disparity
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let mut z = 0.0f32;
            if d.is_finite() && d > 0.0 && d <= maxd {
                z = fb / (d + doffs);
                if !(z.is_finite() && z >= p.depth_min && z <= p.depth_max) {
                    z = 0.0;
                }
            }
            if p.occlusion_mask.is_some() {
                let o = occlusion.map_or(f32::NAN, |o| o[i]);
                if !(o.is_finite() && o <= thr) {
                    z = 0.0;
                }
            }
            if let Some(t) = p.confidence_mask {
                let c = confidence.map_or(f32::NAN, |c| c[i]);
                if !(c.is_finite() && c >= t) {
                    z = 0.0;
                }
            }
            if let Some(t) = p.lr_check {
                if !disparity_right.is_some_and(|r| lr_consistent(r, k.width as usize, i, d, t)) {
                    z = 0.0;
                }
            }
            z
        })
        .collect()
}

/// Weights of the depth map `depth` with its normal map `normals` (texels, `w` = 1 where
/// there is a normal; needed for the view-angle weight) (see the module documentation).
pub fn weight(depth: &[f32], normals: Option<&[[f32; 4]]>, occlusion: Option<&[f32]>, confidence: Option<&[f32]>, k: &Intrinsics, p: &DepthParams) -> Vec<f32> {
    let c = Camera32::from(k);
    let w = c.width;
    let mut out = vec![0.0f32; depth.len()];
    for (i, o) in out.iter_mut().enumerate() {
        let z = depth[i];
        if z.is_nan() || z <= 0.0 {
            continue;
        }
        let mut wt = 1.0f32;
        if p.occlusion_weight {
            let o = occlusion.map_or(f32::NAN, |o| o[i]);
            wt = if o.is_finite() { wt * (1.0 - o.clamp(0.0, 1.0)) } else { 0.0 };
        }
        if p.confidence_weight {
            let c = confidence.map_or(f32::NAN, |c| c[i]);
            wt = if c.is_finite() { wt * c.clamp(0.0, 1.0) } else { 0.0 };
        }
        if p.angle_weight {
            let n = normals.map_or([0.0; 4], |n| n[i]);
            wt = if n[3] > 0.0 {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let r = [(x - c.cx) / c.fx, (y - c.cy) / c.fy, 1.0];
                let rl = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                wt * ((n[0] * r[0] + n[1] * r[1] + n[2] * r[2]).abs() / rl)
            } else {
                0.0
            };
        }
        *o = wt;
    }
    out
}
