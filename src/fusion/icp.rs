//! ICP on the host, the tracking's CPU half (KinectFusion: Newcombe et al., ISMAR 2011): the
//! tracker's parameters ([`IcpParams`]), the pyramid's intrinsics, an iteration's normal
//! equations ([`Sums`]) and their f64 solve, the pose update and the loop over the levels
//! ([`run_icp`]) with its failure checks ([`TrackFailure`], [`TrackReport`]). The GPU tracker
//! ([`crate::fusion::tracking::Tracker`]) and the CPU oracle ([`crate::fusion::reference::tracking`])
//! both make the sums and share this loop.
//!
//! **Per iteration** each pixel's vertex `p = T p_c` and normal `n = R n_c` under the current
//! estimate `T` (camera-to-world) are matched to the nearest model pixel's vertex `v_m` and
//! normal `n_m` (world). The pair is an inlier when `|p - v_m| <=` [`IcpParams::level_gate`] and
//! `n . n_m >= cos(`[`IcpParams::angle_gate_deg`]`)`. With `q = p - c` (`c` the estimate's camera
//! centre, which conditions the system) the inlier's residual is `r = n_m . (p - v_m)` and its
//! Jacobian `J = (q x n_m, n_m)` for the increment `x = (w, t)`: `p' = R(w) (p - c) + c + t`. The
//! sums are `J J^T` (upper triangle), `J r`, `r^2` and the counts; [`solve`] solves
//! `(sum J J^T) x = -sum J r` in f64 (Cholesky), [`apply_increment`] applies `x` as `T <- T_x T`.
//! The finest level stops before its last iteration, after at least three, once an update is
//! under [`IcpParams::converged_translation`] and [`IcpParams::converged_rotation_deg`] (the
//! coarser levels, a sixteenth and a quarter of the pixels, always run theirs).
//!
//! **The photometric term** (optional, [`IcpParams::photometric_weight`]; off in KinectFusion):
//! point-to-plane ICP on stereo depth, whose errors are smooth, slides along walls and floors that
//! its blurred edges no longer pin down. The term ties each inlier's colour to the reference frame
//! (the last fused frame, whose pose the model maps are raycast from), as dense RGB-D odometry
//! does (Steinbruecker et al., ICCV-W 2011; Kerl et al., ICRA 2013): with `I` the frame's
//! luminance at the level, `I_ref` the reference's, sampled bilinearly with its Sobel gradient at
//! the point's projection `u = pi(p_m)` (`p_m` the point in the model camera, this level's
//! intrinsics), `r = I_ref(u) - I` and `J = sqrt(w) (q x g, g)` with
//! `g = R_model^T (dpi/dp_m)^T grad I_ref`, added to the same normal equations (`r^2` and the
//! counts stay the geometry's). Its linearisation holds within a pixel or two, so it runs as a
//! second coarse-to-fine pass ([`IcpParams::photometric_iterations`]) from where the geometric
//! pass ended. Residuals over [`IcpParams::photometric_gate`] are left out (occlusion,
//! highlights).
//!
//! **Failure**: a level with fewer inliers than [`IcpParams::min_inlier_fraction`] of its valid
//! pixels (or [`IcpParams::min_inliers`]), a singular system, a non-finite update, or a final pose
//! farther from the initial estimate than [`IcpParams::max_translation`] /
//! [`IcpParams::max_rotation_deg`]: the frame is reported as not tracked and must not be fused
//! ([`crate::fusion::Reconstruction`] skips it).

use crate::error::{Error, Result};
use crate::fusion::camera::{Intrinsics, Pose};

/// A map's texels (4 channels a pixel), row-major.
pub type Texels = Vec<[f32; 4]>;

/// Pyramid levels.
pub const LEVELS: usize = 3;
/// The photometric term's weight for stereo depth ([`crate::fusion::ReconstructionParams::for_stereo`],
/// `drnet-wgpu reconstruct` on a stereo video; docs/reconstruction.md, "Tracking with the
/// photometric term").
pub const STEREO_PHOTOMETRIC_WEIGHT: f32 = 0.1;
/// Values summed per iteration (see [`Sums`]).
pub const N_SUMS: usize = 32;
/// How the tracker matches, iterates and decides that a frame failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpParams {
    /// Iterations per level, finest first (KinectFusion: 10, 5, 4); run coarse to fine.
    pub iterations: [u32; LEVELS],
    /// The finest level stops before its last iteration, after at least three, once an update
    /// moves the estimate by less than this (metres)...
    pub converged_translation: f64,
    /// ... and turns it by less than this (degrees); 0 for either: every iteration runs.
    pub converged_rotation_deg: f64,
    /// Largest distance (metres) between a point and its model point.
    pub distance_gate: f32,
    /// Largest angle (degrees) between a point's normal and its model point's.
    pub angle_gate_deg: f32,
    /// Bilateral filter of the tracking depth: window radius (px; 0 = no filter), spatial sigma
    /// (px) and depth sigma relative to the centre pixel's depth.
    pub filter_radius: u32,
    pub sigma_space: f32,
    pub sigma_depth: f32,
    /// Depths outside this range (metres) are not used.
    pub depth_min: f32,
    pub depth_max: f32,
    /// A level fails with fewer inliers than this share of its valid pixels...
    pub min_inlier_fraction: f32,
    /// ... or fewer than this many.
    pub min_inliers: u32,
    /// The frame fails when the estimate moves farther than this from the initial pose (metres)...
    pub max_translation: f64,
    /// ... or turns by more than this (degrees).
    pub max_rotation_deg: f64,
    /// Weight of the photometric term (0: off, KinectFusion's geometry alone; see the module
    /// documentation): each inlier whose point also lands inside the reference image adds
    /// `w (I_ref(pi(p_model)) - I(u))^2`, intensities in [0, 1], to the point-to-plane cost.
    /// Needs the frames' colour ([`crate::fusion::tracking::Tracker::set_intensity`]).
    pub photometric_weight: f32,
    /// A pixel's photometric residual is used only under this (intensity, 0..1): occlusions,
    /// highlights and pixels that left the view are not pulled in.
    pub photometric_gate: f32,
    /// Iterations per level, finest first, of the second pass with the photometric term, run
    /// coarse to fine after the geometric pass from where it ended (the term's linearisation
    /// holds within a pixel or two of the answer, not from the initial estimate).
    pub photometric_iterations: [u32; LEVELS],
}

impl Default for IcpParams {
    fn default() -> Self {
        IcpParams::for_voxel(0.004)
    }
}

impl IcpParams {
    /// KinectFusion's settings for a volume of voxel edge `voxel` (metres): 10 / 5 / 4
    /// iterations at most (the finest level stops once an update moves the estimate less than
    /// 0.5 % of a voxel and turns it less than 0.001 degrees), a 20 degree normal gate and a
    /// distance gate of 10 mm at voxels up to 4 mm (KinectFusion's 10 mm at 5.9 mm voxels,
    /// KinectFusionLib's 10 mm at 2 mm), 2.5 voxels above (a coarser volume is chosen for
    /// noisier depth, whose points lie farther from the model); a 5x5 bilateral window, sigma
    /// 1.5 px and 2 % of the depth.
    pub fn for_voxel(voxel: f32) -> IcpParams {
        IcpParams {
            iterations: [10, 5, 4],
            converged_translation: 0.005 * voxel as f64,
            converged_rotation_deg: 1e-3,
            distance_gate: (2.5 * voxel).max(0.01),
            angle_gate_deg: 20.0,
            filter_radius: 2,
            sigma_space: 1.5,
            sigma_depth: 0.02,
            depth_min: 0.1,
            depth_max: 10.0,
            min_inlier_fraction: 0.1,
            min_inliers: 12,
            max_translation: 0.2,
            max_rotation_deg: 20.0,
            photometric_weight: 0.0,
            photometric_gate: 0.2,
            photometric_iterations: [6, 10, 20],
        }
    }

    pub fn validate(&self) -> Result<()> {
        let p = self;
        let pos = |v: f32| v.is_finite() && v > 0.0;
        let ok = pos(p.distance_gate)
            && p.angle_gate_deg.is_finite()
            && p.angle_gate_deg > 0.0
            && p.angle_gate_deg < 90.0
            && pos(p.sigma_space)
            && pos(p.sigma_depth)
            && p.depth_min.is_finite()
            && p.depth_min >= 0.0
            && p.depth_max.is_finite()
            && p.depth_max > p.depth_min
            && (0.0..=1.0).contains(&p.min_inlier_fraction)
            && p.max_translation.is_finite()
            && p.max_translation > 0.0
            && p.max_rotation_deg.is_finite()
            && p.max_rotation_deg > 0.0
            && p.converged_translation.is_finite()
            && p.converged_translation >= 0.0
            && p.converged_rotation_deg.is_finite()
            && p.converged_rotation_deg >= 0.0
            && p.filter_radius <= 16
            && p.photometric_weight.is_finite()
            && p.photometric_weight >= 0.0
            && pos(p.photometric_gate)
            && p.iterations.iter().any(|&i| i > 0);
        if !ok {
            return Err(Error::InvalidArgument(format!(
                "ICP parameters {p:?}: need positive gates (angle under 90 degrees), filter sigmas, motion limits, \
                 0 <= depth min < depth max, an inlier fraction in [0, 1], a filter radius up to 16, some iterations, \
                 convergence thresholds >= 0, a photometric weight >= 0 and a positive photometric gate"
            )));
        }
        Ok(())
    }

    /// The distance gate at pyramid level `l`: [`IcpParams::distance_gate`] times `2^l`, as a
    /// coarse level's pixels are `2^l` times larger (the nearest model pixel farther away) and
    /// its iterations start from the initial estimate, before the fine levels refine it.
    pub fn level_gate(&self, l: usize) -> f32 {
        self.distance_gate * (1u32 << l) as f32
    }

    /// The angle gate as the cosine the kernels compare with (f32).
    pub fn cos_gate(&self) -> f32 {
        (self.angle_gate_deg as f64).to_radians().cos() as f32
    }
}

/// The intrinsics of the pyramid's levels (level 0 is `k`); fails when a level would be empty.
pub fn pyramid_intrinsics(k: &Intrinsics) -> Result<[Intrinsics; LEVELS]> {
    k.validate()?;
    let mut out = [*k; LEVELS];
    for l in 1..LEVELS {
        let f = out[l - 1];
        out[l] = Intrinsics { fx: f.fx / 2.0, fy: f.fy / 2.0, cx: (f.cx - 0.5) / 2.0, cy: (f.cy - 0.5) / 2.0, width: f.width / 2, height: f.height / 2 };
        if out[l].width == 0 || out[l].height == 0 {
            return Err(Error::InvalidArgument(format!("a {}x{} frame is too small for a {LEVELS}-level tracking pyramid (at least {}x{})", k.width, k.height, 1 << (LEVELS - 1), 1 << (LEVELS - 1))));
        }
    }
    Ok(out)
}

/// The luminance (Rec. 601) of RGB in [0, 1], 3 values a pixel: the photometric term's intensity.
pub fn luminance(rgb: &[f32]) -> Vec<f32> {
    rgb.chunks_exact(3).map(|c| 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]).collect()
}

/// The intensity at every pyramid level: level 0 the frame's, level `l + 1` the mean of level
/// `l`'s 2x2 blocks (the levels' sizes of [`pyramid_intrinsics`]).
pub fn intensity_pyramid(intensity: &[f32], ks: &[Intrinsics; LEVELS]) -> Vec<Vec<f32>> {
    let mut out = vec![intensity.to_vec()];
    for l in 1..LEVELS {
        let (w, (wc, hc)) = (ks[l - 1].width as usize, (ks[l].width as usize, ks[l].height as usize));
        let fine = &out[l - 1];
        let mut level = vec![0.0f32; wc * hc];
        for y in 0..hc {
            for x in 0..wc {
                let i = 2 * y * w + 2 * x;
                level[y * wc + x] = 0.25 * ((fine[i] + fine[i + 1]) + (fine[i + w] + fine[i + w + 1]));
            }
        }
        out.push(level);
    }
    out
}

/// A reference image for the photometric term: per pixel (I, dI/du, dI/dv, 1), the gradient by
/// the 3x3 Sobel operator (divided by 8: intensity per pixel); the border pixels, which have no
/// gradient, are (I, 0, 0, 0), not used.
pub fn reference_texels(intensity: &[f32], width: usize, height: usize) -> Texels {
    let at = |x: usize, y: usize| intensity[y * width + x];
    let mut out = vec![[0.0f32; 4]; width * height];
    for y in 0..height {
        for x in 0..width {
            let i = at(x, y);
            out[y * width + x] = if x == 0 || y == 0 || x + 1 == width || y + 1 == height {
                [i, 0.0, 0.0, 0.0]
            } else {
                let gx = (at(x + 1, y - 1) + 2.0 * at(x + 1, y) + at(x + 1, y + 1)) - (at(x - 1, y - 1) + 2.0 * at(x - 1, y) + at(x - 1, y + 1));
                let gy = (at(x - 1, y + 1) + 2.0 * at(x, y + 1) + at(x + 1, y + 1)) - (at(x - 1, y - 1) + 2.0 * at(x, y - 1) + at(x + 1, y - 1));
                [i, gx / 8.0, gy / 8.0, 1.0]
            };
        }
    }
    out
}

/// One iteration's sums, unpacked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sums {
    /// `sum J J^T`.
    pub a: [[f64; 6]; 6],
    /// `sum J r`.
    pub b: [f64; 6],
    /// `sum r^2`.
    pub r2: f64,
    pub inliers: u32,
    /// Pixels whose model pixel is known (before the gates).
    pub candidates: u32,
    /// Pixels with a valid vertex and normal.
    pub valid: u32,
}

impl Sums {
    /// From the kernels' 32 values (see `shaders/fusion_icp.wgsl`).
    #[allow(clippy::needless_range_loop)] // a symmetric matrix reads best by its indices
    pub fn unpack(v: &[f64; N_SUMS]) -> Sums {
        let mut a = [[0.0; 6]; 6];
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                a[i][j] = v[k];
                a[j][i] = v[k];
                k += 1;
            }
        }
        let b = [v[21], v[22], v[23], v[24], v[25], v[26]];
        Sums { a, b, r2: v[27], inliers: v[28].round() as u32, candidates: v[29].round() as u32, valid: v[30].round() as u32 }
    }

    /// Root mean square point-to-plane residual of the inliers (metres).
    pub fn rmse(&self) -> f64 {
        if self.inliers == 0 {
            0.0
        } else {
            (self.r2 / self.inliers as f64).sqrt()
        }
    }
}

/// Smallest pivot of the Jacobi-scaled system (unit diagonal) that counts as constrained. A
/// motion the correspondences leave free gives a pivot of 0 or of the sums' f32 rounding (1e-7
/// relative); the table scene of the tests gives 4e-2 to 6e-2 at every level, one plane in view
/// 0 (`cargo test --release --test fusion_tracking -- --nocapture`).
pub const MIN_PIVOT: f64 = 1e-4;

/// Solves `a x = -b` in f64: Jacobi scaling (`d = diag(a)^-1/2`, so the rotation and translation
/// parts compare whatever the scene's scale), then Cholesky. `None` when a scaled pivot is under
/// [`MIN_PIVOT`] (the correspondences do not constrain every motion, e.g. one plane in view) or a
/// value is not finite.
pub fn solve(s: &Sums) -> Option<[f64; 6]> {
    let (l, d, pivot) = factor(s)?;
    if pivot.is_nan() || pivot <= MIN_PIVOT {
        return None;
    }
    let mut y = [0.0f64; 6];
    for i in 0..6 {
        let mut sum = -s.b[i] * d[i];
        for k in 0..i {
            sum -= l[i][k] * y[k];
        }
        y[i] = sum / l[i][i];
    }
    let mut x = [0.0f64; 6];
    for i in (0..6).rev() {
        let mut sum = y[i];
        for k in i + 1..6 {
            sum -= l[k][i] * x[k];
        }
        x[i] = sum / l[i][i];
    }
    let x: [f64; 6] = std::array::from_fn(|i| x[i] * d[i]);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The smallest pivot of the Jacobi-scaled Cholesky factorisation of `sum J J^T` (1 for six
/// independent, equally constrained motions; near 0 when one is free); 0 when not positive
/// definite or not finite.
pub fn conditioning(s: &Sums) -> f64 {
    factor(s).map_or(0.0, |(_, _, p)| p)
}

/// The Cholesky factor of the Jacobi-scaled `a`, the scaling and the smallest pivot; the
/// factorisation stops (pivot 0) at the first non-positive pivot.
#[allow(clippy::needless_range_loop)] // Cholesky as the textbook writes it
fn factor(s: &Sums) -> Option<([[f64; 6]; 6], [f64; 6], f64)> {
    let a = &s.a;
    if !(0..6).all(|i| a[i][i].is_finite() && a[i][i] > 0.0) || !s.b.iter().all(|v| v.is_finite()) {
        return None;
    }
    let d: [f64; 6] = std::array::from_fn(|i| 1.0 / a[i][i].sqrt());
    let mut l = [[0.0f64; 6]; 6];
    let mut pivot = f64::INFINITY;
    for i in 0..6 {
        for j in 0..=i {
            let mut sum = a[i][j] * d[i] * d[j];
            for k in 0..j {
                sum -= l[i][k] * l[j][k];
            }
            if i == j {
                if sum.is_nan() || sum <= 0.0 {
                    return Some((l, d, 0.0));
                }
                pivot = pivot.min(sum);
                l[i][i] = sum.sqrt();
            } else {
                l[i][j] = sum / l[j][j];
            }
        }
    }
    Some((l, d, pivot))
}

/// The rotation `exp([w]x)` (Rodrigues).
pub fn rotation_exp(w: [f64; 3]) -> [[f64; 3]; 3] {
    let th = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    let (a, b) = if th < 1e-8 { (1.0 - th * th / 6.0, 0.5 - th * th / 24.0) } else { (th.sin() / th, (1.0 - th.cos()) / (th * th)) };
    let k = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let k2: f64 = (0..3).map(|m| k[i][m] * k[m][j]).sum();
            r[i][j] = if i == j { 1.0 } else { 0.0 } + a * k[i][j] + b * k2;
        }
    }
    r
}

/// `estimate` moved by the increment `x = (w, t)` about the centre `c`: `p' = R(w) (p - c) + c + t`
/// applied after the estimate.
pub fn apply_increment(estimate: &Pose, x: &[f64; 6], c: [f64; 3]) -> Pose {
    let r = rotation_exp([x[0], x[1], x[2]]);
    let rot = Pose { r, t: [0.0; 3] };
    let rc = rot.apply(c);
    let inc = Pose { r, t: [c[0] + x[3] - rc[0], c[1] + x[4] - rc[1], c[2] + x[5] - rc[2]] };
    let mut p = inc.compose(estimate);
    orthonormalise(&mut p.r);
    p
}

/// Re-orthonormalises a rotation that drifted by rounding (Gram-Schmidt on the rows).
fn orthonormalise(r: &mut [[f64; 3]; 3]) {
    let n = |v: [f64; 3]| {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / l, v[1] / l, v[2] / l]
    };
    let x = n(r[0]);
    let d = x[0] * r[1][0] + x[1] * r[1][1] + x[2] * r[1][2];
    let y = n([r[1][0] - d * x[0], r[1][1] - d * x[1], r[1][2] - d * x[2]]);
    let z = [x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]];
    *r = [x, y, z];
}

/// The motion between two poses: (translation in metres, rotation in degrees).
pub fn pose_distance(a: &Pose, b: &Pose) -> (f64, f64) {
    let d = a.inverse().compose(b);
    let tr = d.r[0][0] + d.r[1][1] + d.r[2][2];
    let angle = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    ((d.t[0] * d.t[0] + d.t[1] * d.t[1] + d.t[2] * d.t[2]).sqrt(), angle)
}

/// Why a frame was not tracked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrackFailure {
    /// A level had too few inliers (`level` 0 is the finest).
    TooFewInliers { level: usize, inliers: u32, needed: u32, valid: u32 },
    /// The inliers did not constrain every motion (e.g. one plane in view).
    Degenerate { level: usize, inliers: u32 },
    /// The update was not finite.
    NonFinite { level: usize },
    /// The estimate moved farther from the initial pose than the limits allow.
    TooFar { translation_m: f64, rotation_deg: f64 },
}

impl std::fmt::Display for TrackFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            TrackFailure::TooFewInliers { level, inliers, needed, valid } => {
                write!(f, "too few ICP inliers at pyramid level {level}: {inliers} of {valid} valid pixels, {needed} needed")
            }
            TrackFailure::Degenerate { level, inliers } => write!(f, "ICP system singular at pyramid level {level} ({inliers} inliers): the view does not constrain every motion"),
            TrackFailure::NonFinite { level } => write!(f, "non-finite ICP update at pyramid level {level}"),
            TrackFailure::TooFar { translation_m, rotation_deg } => {
                write!(f, "ICP moved the camera {:.1} cm and {rotation_deg:.1} degrees from its previous pose, over the limit", translation_m * 100.0)
            }
        }
    }
}

/// What tracking one frame found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackReport {
    /// The estimated pose (camera-to-world); the initial pose when tracking failed.
    pub pose: Pose,
    /// `None` when the frame was tracked.
    pub failure: Option<TrackFailure>,
    /// Inliers and valid pixels of the last iteration at the finest level run.
    pub inliers: u32,
    pub valid: u32,
    /// Point-to-plane RMS residual of those inliers (metres).
    pub rmse: f64,
    /// Iterations run.
    pub iterations: u32,
}

impl TrackReport {
    pub fn tracked(&self) -> bool {
        self.failure.is_none()
    }
}

/// Iterations the finest level runs before it may stop converged.
const MIN_FINEST_ITERATIONS: u32 = 3;

/// Whether the update `x` (rotation vector, radians, then translation, metres) is under both of
/// `params`' convergence thresholds.
fn converged(params: &IcpParams, x: &[f64; 6]) -> bool {
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    norm(&x[3..]) < params.converged_translation && norm(&x[..3]).to_degrees() < params.converged_rotation_deg
}

/// The ICP loop shared by the GPU tracker and the CPU reference: `reduce(level, estimate)`
/// gives an iteration's sums; levels coarse to fine, the finest stopping once converged, the
/// checks of [`TrackFailure`].
pub fn run_icp(params: &IcpParams, initial: &Pose, photometric: bool, mut reduce: impl FnMut(usize, &Pose, bool) -> Result<Sums>) -> Result<TrackReport> {
    let mut est = *initial;
    let mut report = TrackReport { pose: *initial, failure: None, inliers: 0, valid: 0, rmse: 0.0, iterations: 0 };
    let fail = |mut r: TrackReport, f: TrackFailure| {
        r.pose = *initial;
        r.failure = Some(f);
        Ok(r)
    };
    // the geometry alone, coarse to fine; then, with the photometric term, coarse to fine again
    // from there (within its basin: a pixel or two at the coarsest level)
    let stages = [(params.iterations, false), (params.photometric_iterations, true)];
    let run = if photometric && params.photometric_weight > 0.0 { 2 } else { 1 };
    for (iterations, photo) in stages.into_iter().take(run) {
    for l in (0..LEVELS).rev() {
        for it in 0..iterations[l] {
            let s = reduce(l, &est, photo)?;
            report.iterations += 1;
            report.inliers = s.inliers;
            report.valid = s.valid;
            report.rmse = s.rmse();
            let needed = ((params.min_inlier_fraction as f64 * s.valid as f64).ceil() as u32).max(params.min_inliers);
            if s.inliers < needed {
                return fail(report, TrackFailure::TooFewInliers { level: l, inliers: s.inliers, needed, valid: s.valid });
            }
            let Some(x) = solve(&s) else {
                let f = if s.a.iter().flatten().chain(&s.b).all(|v| v.is_finite()) { TrackFailure::Degenerate { level: l, inliers: s.inliers } } else { TrackFailure::NonFinite { level: l } };
                return fail(report, f);
            };
            est = apply_increment(&est, &x, est.t);
            if est.validate().is_err() {
                return fail(report, TrackFailure::NonFinite { level: l });
            }
            if l == 0 && it + 1 >= MIN_FINEST_ITERATIONS && converged(params, &x) {
                break;
            }
        }
    }
    }
    let (translation_m, rotation_deg) = pose_distance(initial, &est);
    if translation_m > params.max_translation || rotation_deg > params.max_rotation_deg {
        return fail(report, TrackFailure::TooFar { translation_m, rotation_deg });
    }
    report.pose = est;
    Ok(report)
}
