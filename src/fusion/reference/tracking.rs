//! The plain CPU version of the tracking kernels ([`crate::fusion::tracking`]): the same f32
//! expressions in the same order, sums accumulated in f64. The level-0 filter and the vertex
//! and normal maps are the production CPU ones ([`crate::fusion::normals`]).

use crate::error::Result;
use crate::fusion::camera::{rotate, transform, Camera32, Intrinsics, Mat4, Pose};
use crate::fusion::icp::{pyramid_intrinsics, run_icp, IcpParams, Sums, Texels, TrackReport, LEVELS, N_SUMS};
use crate::fusion::normals::{bilateral, vertex_normal};

/// Level `l + 1` (`w / 2 x h / 2`) from level `l` (`w x h`).
pub fn downsample(fine: &[f32], w: usize, h: usize, p: &IcpParams) -> Vec<f32> {
    let (wc, hc) = (w / 2, h / 2);
    let mut out = vec![0.0f32; wc * hc];
    for y in 0..hc {
        for x in 0..wc {
            let d: [f32; 4] = [0, 1, 2, 3].map(|i| fine[(2 * y + (i >> 1)) * w + 2 * x + (i & 1)]);
            let mut dmin = 0.0f32;
            for &v in &d {
                if v > 0.0 && (dmin == 0.0 || v < dmin) {
                    dmin = v;
                }
            }
            if dmin > 0.0 {
                let thr = 3.0 * p.sigma_depth * dmin;
                let (mut sum, mut n) = (0.0f32, 0.0f32);
                for &v in &d {
                    if v > 0.0 && v - dmin <= thr {
                        sum += v;
                        n += 1.0;
                    }
                }
                out[y * wc + x] = sum / n;
            }
        }
    }
    out
}

/// The levels' depth maps: level 0 the filtered depth, then halved.
pub fn pyramid(depth: &[f32], k: &Intrinsics, p: &IcpParams) -> Result<Vec<Vec<f32>>> {
    let ks = pyramid_intrinsics(k)?;
    let mut out = vec![bilateral(depth, k.width as usize, k.height as usize, p)];
    for l in 1..LEVELS {
        let prev = &ks[l - 1];
        let next = downsample(&out[l - 1], prev.width as usize, prev.height as usize, p);
        out.push(next);
    }
    Ok(out)
}

/// Host model maps: world vertex (`w` = depth, 0 where none) and normal texels.
pub struct HostModel<'a> {
    pub vertex: &'a [[f32; 4]],
    pub normal: &'a [[f32; 4]],
    pub intrinsics: Intrinsics,
    pub pose: Pose,
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// One iteration's sums (see `shaders/fusion_icp.wgsl`), accumulated in f64.
pub fn reduce(level: usize, vertex: &[[f32; 4]], normal: &[[f32; 4]], model: &HostModel, estimate: &Pose, p: &IcpParams) -> Sums {
    let t_est: Mat4 = estimate.matrix_f32();
    let t_model: Mat4 = model.pose.inverse().matrix_f32();
    let mk = Camera32::from(&model.intrinsics);
    let c = estimate.t.map(|v| v as f32);
    let (gate, cos_gate) = (p.level_gate(level), p.cos_gate());
    let mut s = [0.0f64; N_SUMS];
    for (fv, fnr) in vertex.iter().zip(normal) {
        if fv[3] == 0.0 || fnr[3] == 0.0 {
            continue;
        }
        s[30] += 1.0;
        let pw = transform(&t_est, [fv[0], fv[1], fv[2]]);
        let nw = rotate(&t_est, [fnr[0], fnr[1], fnr[2]]);
        let pm = transform(&t_model, pw);
        if pm[2] <= 0.0 {
            continue;
        }
        let u = mk.fx * pm[0] / pm[2] + mk.cx;
        let v = mk.fy * pm[1] / pm[2] + mk.cy;
        let (ui, vi) = ((u + 0.5).floor(), (v + 0.5).floor());
        if !(ui >= 0.0 && vi >= 0.0 && ui < mk.width as f32 && vi < mk.height as f32) {
            continue;
        }
        let m = vi as usize * mk.width + ui as usize;
        let (mv, mn) = (model.vertex[m], model.normal[m]);
        let mn = [mn[0], mn[1], mn[2]];
        if !(mv[3] > 0.0 && mv[..3].iter().chain(&mn).all(|x| x.is_finite())) {
            continue;
        }
        s[29] += 1.0;
        let diff = [pw[0] - mv[0], pw[1] - mv[1], pw[2] - mv[2]];
        if dot(diff, diff) > gate * gate || dot(nw, mn) < cos_gate {
            continue;
        }
        s[28] += 1.0;
        let r = dot(mn, diff);
        let jr = cross([pw[0] - c[0], pw[1] - c[1], pw[2] - c[2]], mn);
        let j = [jr[0], jr[1], jr[2], mn[0], mn[1], mn[2]];
        let mut k = 0;
        for a in 0..6 {
            for b in a..6 {
                s[k] += (j[a] * j[b]) as f64;
                k += 1;
            }
        }
        for a in 0..6 {
            s[21 + a] += (j[a] * r) as f64;
        }
        s[27] += (r * r) as f64;
    }
    Sums::unpack(&s)
}

/// The whole tracking of one frame on the CPU: pyramid, maps, the ICP loop.
pub fn track(depth: &[f32], k: &Intrinsics, model: &HostModel, initial: &Pose, p: &IcpParams) -> Result<TrackReport> {
    let ks = pyramid_intrinsics(k)?;
    let maps: Vec<(Texels, Texels)> = pyramid(depth, k, p)?.iter().zip(&ks).map(|(d, kl)| vertex_normal(d, kl)).collect();
    run_icp(p, initial, |l, est| Ok(reduce(l, &maps[l].0, &maps[l].1, model, est, p)))
}
