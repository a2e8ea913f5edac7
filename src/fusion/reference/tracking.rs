//! The plain CPU version of the tracking kernels ([`crate::fusion::tracking`]): the same f32
//! expressions in the same order, sums accumulated in f64. The level-0 filter and the vertex
//! and normal maps are the production CPU ones ([`crate::fusion::normals`]).

use crate::error::Result;
use crate::fusion::camera::{rotate, transform, Camera32, Intrinsics, Mat4, Pose};
use crate::fusion::icp::{intensity_pyramid, luminance, pyramid_intrinsics, reference_texels, run_icp, IcpParams, Sums, Texels, TrackReport, LEVELS, N_SUMS};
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

/// The photometric term's images at one level: the frame's intensity and the reference texels
/// ([`crate::fusion::icp::reference_texels`]), with the level's intrinsics.
pub struct HostPhotometric<'a> {
    pub intensity: &'a [f32],
    pub reference: &'a [[f32; 4]],
    pub level: Intrinsics,
}

/// Adds the row `(jr, jt)` with residual `r` to `J J^T` and `J r` (f32 products, f64 sums).
fn add_row(s: &mut [f64; N_SUMS], jr: [f32; 3], jt: [f32; 3], r: f32) {
    let j = [jr[0], jr[1], jr[2], jt[0], jt[1], jt[2]];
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
}

/// An inlier's photometric row (as `photometric` in `shaders/fusion_icp.wgsl`): pixel `(x, y)`
/// of the level, `q` its world point less the centre, `pm` the point in the model camera,
/// `t_model` the model's world-to-camera.
#[allow(clippy::too_many_arguments, clippy::neg_cmp_op_on_partial_ord)] // the kernel's arguments; NaN fails the gate
fn photometric(s: &mut [f64; N_SUMS], ph: &HostPhotometric, x: usize, y: usize, q: [f32; 3], pm: [f32; 3], t_model: &Mat4, p: &IcpParams) {
    let k = Camera32::from(&ph.level);
    let (w, h) = (ph.level.width as usize, ph.level.height as usize);
    let u = k.fx * pm[0] / pm[2] + k.cx;
    let v = k.fy * pm[1] / pm[2] + k.cy;
    let (u0, v0) = (u.floor(), v.floor());
    if !(u0 >= 0.0 && v0 >= 0.0 && u0 + 1.0 < w as f32 && v0 + 1.0 < h as f32) {
        return;
    }
    let (fu, fv) = (u - u0, v - v0);
    let (a, b) = (u0 as usize, v0 as usize);
    let t = |dx: usize, dy: usize| ph.reference[(b + dy) * w + a + dx];
    let (t00, t10, t01, t11) = (t(0, 0), t(1, 0), t(0, 1), t(1, 1));
    if t00[3].min(t10[3]).min(t01[3].min(t11[3])) == 0.0 {
        return;
    }
    let smp: [f32; 4] = std::array::from_fn(|c| (t00[c] * (1.0 - fu) + t10[c] * fu) * (1.0 - fv) + (t01[c] * (1.0 - fu) + t11[c] * fu) * fv);
    let r = smp[0] - ph.intensity[y * w + x];
    if !(r.abs() <= p.photometric_gate) {
        return;
    }
    let iz = 1.0 / pm[2];
    let gu = k.fx * smp[1] * iz;
    let gv = k.fy * smp[2] * iz;
    let gc = [gu, gv, -(gu * pm[0] + gv * pm[1]) * iz];
    let gw: [f32; 3] = std::array::from_fn(|i| gc[0] * t_model[0][i] + gc[1] * t_model[1][i] + gc[2] * t_model[2][i]);
    let sw = p.photometric_weight.sqrt();
    let g = gw.map(|x| sw * x);
    add_row(s, cross(q, g), g, sw * r);
}

/// One iteration's sums (see `shaders/fusion_icp.wgsl`), accumulated in f64; with
/// `photometric`, each inlier's photometric row too.
#[allow(clippy::too_many_arguments)]
pub fn reduce(level: usize, vertex: &[[f32; 4]], normal: &[[f32; 4]], model: &HostModel, estimate: &Pose, p: &IcpParams, photometric_images: Option<&HostPhotometric>) -> Sums {
    let t_est: Mat4 = estimate.matrix_f32();
    let t_model: Mat4 = model.pose.inverse().matrix_f32();
    let mk = Camera32::from(&model.intrinsics);
    let c = estimate.t.map(|v| v as f32);
    let (gate, cos_gate) = (p.level_gate(level), p.cos_gate());
    let mut s = [0.0f64; N_SUMS];
    for (i, (fv, fnr)) in vertex.iter().zip(normal).enumerate() {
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
        let q = [pw[0] - c[0], pw[1] - c[1], pw[2] - c[2]];
        add_row(&mut s, cross(q, mn), mn, r);
        s[27] += (r * r) as f64;
        if let Some(ph) = photometric_images.filter(|_| p.photometric_weight > 0.0) {
            let w = ph.level.width as usize;
            photometric(&mut s, ph, i % w, i / w, q, pm, &t_model, p);
        }
    }
    Sums::unpack(&s)
}

/// The whole tracking of one frame on the CPU: pyramid, maps, the ICP loop; with
/// `photometric` (the frame's and the reference frame's RGB in [0, 1]) the photometric pass too.
pub fn track(depth: &[f32], k: &Intrinsics, model: &HostModel, initial: &Pose, p: &IcpParams, photometric: Option<(&[f32], &[f32])>) -> Result<TrackReport> {
    let ks = pyramid_intrinsics(k)?;
    let maps: Vec<(Texels, Texels)> = pyramid(depth, k, p)?.iter().zip(&ks).map(|(d, kl)| vertex_normal(d, kl)).collect();
    let images: Option<Vec<(Vec<f32>, Texels)>> = photometric.map(|(rgb, reference)| {
        let cur = intensity_pyramid(&luminance(rgb), &ks);
        let refs = intensity_pyramid(&luminance(reference), &ks);
        cur.into_iter().zip(refs.iter().zip(&ks)).map(|(c, (r, kl))| (c, reference_texels(r, kl.width as usize, kl.height as usize))).collect()
    });
    let host = |l: usize| images.as_ref().map(|im| HostPhotometric { intensity: &im[l].0, reference: &im[l].1, level: ks[l] });
    run_icp(p, initial, images.is_some(), |l, est, photo| Ok(reduce(l, &maps[l].0, &maps[l].1, model, est, p, host(l).as_ref().filter(|_| photo))))
}
