//! The CPU version of the stereo depth kernels ([`crate::fusion::stereo`]): the same f32
//! expressions in the same order (the rule: [`crate::fusion::depth`]).

use crate::fusion::camera::{Camera32, Intrinsics};
use crate::fusion::depth::DepthParams;

/// Depth from disparity (see the module documentation); `occlusion` and `confidence` are read
/// only with their masks.
pub fn depth(disparity: &[f32], occlusion: Option<&[f32]>, confidence: Option<&[f32]>, k: &Intrinsics, p: &DepthParams) -> Vec<f32> {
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
