//! Camera tracking as KinectFusion does it (Newcombe et al., ISMAR 2011): point-to-plane ICP
//! of the new frame against the model raycast from the previous pose, with projective data
//! association, on a 3-level pyramid.
//!
//! **Per frame** ([`Tracker::set_frame`], [`Tracker::set_frame_device`]; one submission): the
//! depth is bilateral-filtered (for tracking only; the volume fuses the raw depth) into level 0,
//! halved twice (each level-`l+1` pixel the mean of its 2x2 block's depths within
//! `3 sigma_depth dmin` of the block's nearest depth `dmin`), and each level gets camera-frame
//! vertex and normal maps (normal `cross(V(x, y+1) - V, V(x+1, y) - V)`, towards the camera).
//! Level `l+1` has intrinsics `fx / 2, fy / 2, (cx - 0.5) / 2, (cy - 0.5) / 2` (pixel centres at
//! integers; a coarse pixel is the centre of its 2x2 block).
//!
//! **Per iteration** ([`Tracker::reduce`]): each pixel's vertex `p = T p_c` and normal `n = R n_c`
//! under the current estimate `T` (camera-to-world) are projected into the model view (intrinsics
//! and pose of the raycast maps, full resolution at every level) and matched to the nearest model
//! pixel's vertex `v_m` and normal `n_m` (world). The pair is an inlier when `|p - v_m| <=`
//! [`IcpParams::level_gate`] (the distance gate, doubled per coarser level) and `n . n_m >= cos(`[`IcpParams::angle_gate_deg`]`)`. With
//! `q = p - c` (`c` the estimate's camera centre, which conditions the system) the inlier's
//! residual is `r = n_m . (p - v_m)` and its Jacobian `J = (q x n_m, n_m)` for the increment
//! `x = (w, t)`: `p' = R(w) (p - c) + c + t`. The GPU sums `J J^T` (upper triangle), `J r`, `r^2`
//! and the counts per workgroup, then over the workgroups; the host solves `(sum J J^T) x =
//! -sum J r` in f64 (Cholesky), applies `x` as `T <- T_x T` and iterates
//! ([`IcpParams::iterations`], coarse to fine).
//!
//! **Failure** ([`TrackFailure`]): a level with fewer inliers than
//! [`IcpParams::min_inlier_fraction`] of its valid pixels (or [`IcpParams::min_inliers`]), a
//! singular system, a non-finite update, or a final pose farther from the initial estimate than
//! [`IcpParams::max_translation`] / [`IcpParams::max_rotation_deg`]: the frame is reported as
//! not tracked and must not be fused ([`crate::fusion::Reconstruction`] skips it).
//!
//! [`reference`] is the plain CPU version of every kernel (the tests' oracle).

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::fusion::reference::Camera32;
use crate::fusion::{Intrinsics, Pose, RaycastView};
use crate::gpu::kernel::{groups, Dispatch};
use crate::gpu::shader::{Interface, Shader};
use crate::gpu::tensor::map_read;
use crate::gpu::{Gpu, Pipeline, Shape, Tensor};
use crate::wgsl_struct;

/// A map's texels (4 channels a pixel), row-major.
pub type Texels = Vec<[f32; 4]>;

/// Pyramid levels.
pub const LEVELS: usize = 3;
/// Values summed per iteration (see [`Sums`]).
pub const N_SUMS: usize = 32;
/// Pixels one invocation of the reduction sums, about.
const PIXELS_PER_INVOCATION: u32 = 16;
/// Invocations per workgroup of the reduction (`REDUCE_GROUP` in the shader).
const REDUCE_GROUP: u32 = 64;
/// Most workgroups of the reduction.
const MAX_GROUPS: u32 = 1024;

wgsl_struct! {
    /// The uniforms of every tracking kernel (one buffer per pyramid level).
    pub(crate) struct IcpUniforms {
        /// the frame's camera-to-world estimate, rows, f32
        t_est: [[f32; 4]; 3],
        /// the model view's world-to-camera, rows (inverted in f64, then rounded)
        t_model: [[f32; 4]; 3],
        /// this level's fx, fy, cx, cy
        intr: [f32; 4],
        /// the model maps' fx, fy, cx, cy
        model_intr: [f32; 4],
        /// the linearisation centre (world), 0
        centre: [f32; 4],
        /// distance gate (m), cos of the angle gate, 0, 0
        gates: [f32; 4],
        /// bilateral sigma_space (px), sigma_depth (relative to the depth), depth min, depth max
        bilat: [f32; 4],
        /// level width, height, model maps' width, height
        size: [u32; 4],
        /// bilateral radius, invocations of the reduction, workgroups of the reduction, 0
        misc: [u32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<IcpUniforms>()
}

/// `shaders/fusion_icp.wgsl`: bilateral, downsample, vertex_normal, reduce, finish.
pub static ICP_SHADER: Shader = Shader { name: "fusion_icp", source: include_str!("../../shaders/fusion_icp.wgsl"), interface };

/// How the tracker matches, iterates and decides that a frame failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpParams {
    /// Iterations per level, finest first (KinectFusion: 10, 5, 4); run coarse to fine.
    pub iterations: [u32; LEVELS],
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
}

impl Default for IcpParams {
    fn default() -> Self {
        IcpParams::for_voxel(0.004)
    }
}

impl IcpParams {
    /// KinectFusion's settings for a volume of voxel edge `voxel` (metres): 10 / 5 / 4
    /// iterations, a 20 degree normal gate and a distance gate of 10 mm at voxels up to 4 mm
    /// (KinectFusion's 10 mm at 5.9 mm voxels, KinectFusionLib's 10 mm at 2 mm), 2.5 voxels
    /// above (a coarser volume is chosen for noisier depth, whose points lie farther from the
    /// model); a 5x5 bilateral window, sigma 1.5 px and 2 % of the depth.
    pub fn for_voxel(voxel: f32) -> IcpParams {
        IcpParams {
            iterations: [10, 5, 4],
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
            && p.filter_radius <= 16
            && p.iterations.iter().any(|&i| i > 0);
        if !ok {
            return Err(Error::InvalidArgument(format!(
                "ICP parameters {p:?}: need positive gates (angle under 90 degrees), filter sigmas, motion limits, \
                 0 <= depth min < depth max, an inlier fraction in [0, 1], a filter radius up to 16 and some iterations"
            )));
        }
        Ok(())
    }

    fn uniforms(&self, level_index: usize, level: &Intrinsics, model: Option<(&Intrinsics, &Pose)>, estimate: &Pose, invocations: u32, groups: u32) -> IcpUniforms {
        let cam = Camera32::from(level);
        let rows = |m: [[f32; 4]; 4]| [m[0], m[1], m[2]];
        let (mk, t_model) = match model {
            Some((k, pose)) => (Camera32::from(k), rows(pose.inverse().matrix_f32())),
            None => (cam, rows(Pose::IDENTITY.matrix_f32())),
        };
        let c = estimate.t.map(|v| v as f32);
        IcpUniforms {
            t_est: rows(estimate.matrix_f32()),
            t_model,
            intr: [cam.fx, cam.fy, cam.cx, cam.cy],
            model_intr: [mk.fx, mk.fy, mk.cx, mk.cy],
            centre: [c[0], c[1], c[2], 0.0],
            gates: [self.level_gate(level_index), self.cos_gate(), 0.0, 0.0],
            bilat: [self.sigma_space, self.sigma_depth, self.depth_min, self.depth_max],
            size: [level.width, level.height, mk.width as u32, mk.height as u32],
            misc: [self.filter_radius, invocations, groups, 0],
        }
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

/// Model maps to track against: world vertex (`w` = camera depth, 0 where no hit) and world
/// normal tensors (`height x width`, 4 channels), seen with `intrinsics` from `pose`.
#[derive(Clone, Copy)]
pub struct ModelMaps<'a> {
    pub vertex: &'a Tensor,
    pub normal: &'a Tensor,
    pub intrinsics: Intrinsics,
    pub pose: Pose,
}

impl<'a> ModelMaps<'a> {
    /// The maps of a volume's raycast ([`crate::fusion::Volume::raycast_into`]) from `pose`.
    pub fn from_view(view: &'a RaycastView, pose: &Pose) -> ModelMaps<'a> {
        ModelMaps { vertex: &view.vertex, normal: &view.normal, intrinsics: view.intrinsics, pose: *pose }
    }
}

/// One pyramid level on the device.
struct Level {
    k: Intrinsics,
    uniform: wgpu::Buffer,
    depth: Tensor,
    vertex: Tensor,
    normal: Tensor,
    /// bilateral (level 0) or downsample from the level above
    make_depth: Dispatch,
    vertex_normal: Dispatch,
    /// invocations and workgroups of this level's reduction
    invocations: u32,
    groups: u32,
}

struct Pipelines {
    bilateral: Arc<Pipeline>,
    downsample: Arc<Pipeline>,
    vertex_normal: Arc<Pipeline>,
    reduce: Arc<Pipeline>,
    finish: Arc<Pipeline>,
}

/// The ICP tracker for frames of one size on one device (see the module documentation).
pub struct Tracker {
    gpu: Arc<Gpu>,
    params: IcpParams,
    levels: Vec<Level>,
    pipelines: Pipelines,
    /// The frame's depth when given from the host.
    depth_in: wgpu::Buffer,
    partials: wgpu::Buffer,
    sums: wgpu::Buffer,
    readback: wgpu::Buffer,
}

fn storage(gpu: &Gpu, label: &str, size: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    gpu.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: size.max(16), usage: wgpu::BufferUsages::STORAGE | extra, mapped_at_creation: false })
}

impl Tracker {
    /// A tracker for frames with intrinsics `k` on `gpu`.
    pub fn new(gpu: Arc<Gpu>, k: &Intrinsics, params: IcpParams) -> Result<Tracker> {
        params.validate()?;
        let ks = pyramid_intrinsics(k)?;
        let n = k.width as u64 * k.height as u64;
        if 4 * n > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::InvalidArgument(format!("a {}x{} frame is over this device's max_storage_buffer_binding_size", k.width, k.height)));
        }
        let pipe = |entry| gpu.pipeline(&ICP_SHADER, &[], entry, &[]);
        let pipelines = Pipelines {
            bilateral: pipe("bilateral")?,
            downsample: pipe("downsample")?,
            vertex_normal: pipe("vertex_normal")?,
            reduce: pipe("reduce")?,
            finish: pipe("finish")?,
        };
        let copy_dst = wgpu::BufferUsages::COPY_DST;
        let depth_in = storage(&gpu, "icp depth", 4 * n, copy_dst);
        let partials = storage(&gpu, "icp partial sums", 4 * (N_SUMS as u64) * MAX_GROUPS as u64, copy_dst);
        let sums = storage(&gpu, "icp sums", 4 * N_SUMS as u64, wgpu::BufferUsages::COPY_SRC);
        let readback = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("icp sums readback"),
            size: 4 * N_SUMS as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut levels: Vec<Level> = Vec::with_capacity(LEVELS);
        for (l, kl) in ks.iter().enumerate() {
            let s = Shape::map(4, kl.height, kl.width);
            let depth = Tensor::new(&gpu, Shape::map(1, kl.height, kl.width), "icp depth level")?;
            let vertex = Tensor::new(&gpu, s, "icp vertex level")?;
            let normal = Tensor::new(&gpu, s, "icp normal level")?;
            let pixels = kl.width * kl.height;
            let groups = groups(pixels, REDUCE_GROUP * PIXELS_PER_INVOCATION).clamp(1, MAX_GROUPS);
            let invocations = groups * REDUCE_GROUP;
            let uniform = gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("icp params"),
                size: std::mem::size_of::<IcpUniforms>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | copy_dst,
                mapped_at_creation: false,
            });
            gpu.queue.write_buffer(&uniform, 0, bytemuck::bytes_of(&params.uniforms(l, kl, None, &Pose::IDENTITY, invocations, groups)));
            let wg = [groups_of(kl.width), groups_of(kl.height), 1];
            let make_depth = if l == 0 {
                let bind_group = gpu.bind_group(&pipelines.bilateral, &[("p", uniform.as_entire_binding()), ("depth_in", depth_in.as_entire_binding()), ("depth_out", tv(&depth.view))])?;
                Dispatch { pipeline: pipelines.bilateral.clone(), bind_group, workgroups: wg }
            } else {
                let fine = &levels[l - 1].depth;
                let bind_group = gpu.bind_group(&pipelines.downsample, &[("p", uniform.as_entire_binding()), ("depth_fine", tv(&fine.view)), ("depth_out", tv(&depth.view))])?;
                Dispatch { pipeline: pipelines.downsample.clone(), bind_group, workgroups: wg }
            };
            let bind_group = gpu.bind_group(&pipelines.vertex_normal, &[
                ("p", uniform.as_entire_binding()),
                ("depth_level", tv(&depth.view)),
                ("out_vertex", tv(&vertex.view)),
                ("out_normal", tv(&normal.view)),
            ])?;
            let vertex_normal = Dispatch { pipeline: pipelines.vertex_normal.clone(), bind_group, workgroups: wg };
            levels.push(Level { k: *kl, uniform, depth, vertex, normal, make_depth, vertex_normal, invocations, groups });
        }
        Ok(Tracker { gpu, params, levels, pipelines, depth_in, partials, sums, readback })
    }

    pub fn params(&self) -> &IcpParams {
        &self.params
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    /// The intrinsics of level `l` (0 is the frame's).
    pub fn level_intrinsics(&self, l: usize) -> Intrinsics {
        self.levels[l].k
    }

    /// Device memory of the pyramid and buffers.
    pub fn bytes(&self) -> u64 {
        let maps: u64 = self.levels.iter().map(|l| l.depth.shape.bytes() + l.vertex.shape.bytes() + l.normal.shape.bytes()).sum();
        maps + self.depth_in.size() + self.partials.size()
    }

    /// Makes the frame's pyramid from host depth (metres, row-major, the intrinsics' size).
    pub fn set_frame(&mut self, depth: &[f32]) -> Result<()> {
        let k = self.levels[0].k;
        if depth.len() != (k.width * k.height) as usize {
            return Err(Error::shape("tracking frame", format!("{} depth values for a {}x{} frame", depth.len(), k.width, k.height)));
        }
        self.gpu.queue.write_buffer(&self.depth_in, 0, bytemuck::cast_slice(depth));
        self.encode_pyramid(None)
    }

    /// Makes the frame's pyramid from depth already on the device (f32 metres, `STORAGE`, the
    /// intrinsics' size; 0, non-finite or out of range: invalid). Nothing is read back.
    pub fn set_frame_device(&mut self, depth: &wgpu::Buffer) -> Result<()> {
        let k = self.levels[0].k;
        let need = 4 * k.width as u64 * k.height as u64;
        if depth.size() < need || !depth.usage().contains(wgpu::BufferUsages::STORAGE) {
            return Err(Error::shape("tracking frame", format!("the depth buffer has {} bytes and usage {:?}; a {}x{} frame needs {need} bytes with STORAGE usage", depth.size(), depth.usage(), k.width, k.height)));
        }
        let l0 = &self.levels[0];
        let bind_group = self.gpu.bind_group(&self.pipelines.bilateral, &[("p", l0.uniform.as_entire_binding()), ("depth_in", depth.as_entire_binding()), ("depth_out", tv(&l0.depth.view))])?;
        let d = Dispatch { pipeline: self.pipelines.bilateral.clone(), bind_group, workgroups: l0.make_depth.workgroups };
        self.encode_pyramid(Some(d))
    }

    fn encode_pyramid(&mut self, first: Option<Dispatch>) -> Result<()> {
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        for (l, level) in self.levels.iter().enumerate() {
            // each kernel its own pass, so a level's writes are visible to the next
            let mut pass = enc.begin_compute_pass(&Default::default());
            match (&first, l) {
                (Some(d), 0) => d.encode(&mut pass),
                _ => level.make_depth.encode(&mut pass),
            }
            drop(pass);
            level.vertex_normal.encode(&mut enc.begin_compute_pass(&Default::default()));
        }
        self.gpu.queue.submit([enc.finish()]);
        Ok(())
    }

    /// Level 0's normal map (camera frame, towards the camera, `w` = 1 where there is a normal):
    /// KinectFusion's normals of the bilateral-filtered depth of the frame last set, on the
    /// device (the stereo kernels' view-angle weight reads it).
    pub fn normal_map(&self) -> &Tensor {
        &self.levels[0].normal
    }

    /// Level `l`'s maps read back: (depth, vertex texels, normal texels). Blocks.
    pub fn read_level(&self, l: usize) -> Result<(Vec<f32>, Texels, Texels)> {
        let level = &self.levels[l];
        Ok((level.depth.read(&self.gpu)?, level.vertex.read_texels(&self.gpu)?, level.normal.read_texels(&self.gpu)?))
    }

    /// Fills level `l`'s maps with NaN (tests: every element must then be written).
    pub fn poison_level(&self, l: usize) {
        let level = &self.levels[l];
        for t in [&level.depth, &level.vertex, &level.normal] {
            t.poison(&self.gpu);
        }
    }

    /// One iteration's sums at level `l` for the estimate `estimate` against `model`: the
    /// correspondences, gates and the normal equations, summed on the device, read back. Blocks.
    pub fn reduce(&self, l: usize, model: &ModelMaps, estimate: &Pose) -> Result<Sums> {
        let level = self.levels.get(l).ok_or_else(|| Error::InvalidArgument(format!("pyramid level {l} of {LEVELS}")))?;
        let mk = &model.intrinsics;
        let s = Shape::map(4, mk.height, mk.width);
        if model.vertex.shape != s || model.normal.shape != s {
            return Err(Error::shape("tracking model maps", format!("vertex {} and normal {} maps for {}x{} intrinsics", model.vertex.shape, model.normal.shape, mk.width, mk.height)));
        }
        let u = self.params.uniforms(l, &level.k, Some((mk, &model.pose)), estimate, level.invocations, level.groups);
        self.gpu.queue.write_buffer(&level.uniform, 0, bytemuck::bytes_of(&u));
        let reduce = Dispatch {
            pipeline: self.pipelines.reduce.clone(),
            bind_group: self.gpu.bind_group(&self.pipelines.reduce, &[
                ("p", level.uniform.as_entire_binding()),
                ("frame_vertex", tv(&level.vertex.view)),
                ("frame_normal", tv(&level.normal.view)),
                ("model_vertex", tv(&model.vertex.view)),
                ("model_normal", tv(&model.normal.view)),
                ("partials", self.partials.as_entire_binding()),
            ])?,
            workgroups: [level.groups, 1, 1],
        };
        let finish = Dispatch {
            pipeline: self.pipelines.finish.clone(),
            bind_group: self.gpu.bind_group(&self.pipelines.finish, &[
                ("p", level.uniform.as_entire_binding()),
                ("partials_in", self.partials.as_entire_binding()),
                ("sums", self.sums.as_entire_binding()),
            ])?,
            workgroups: [1, 1, 1],
        };
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        reduce.encode(&mut enc.begin_compute_pass(&Default::default()));
        finish.encode(&mut enc.begin_compute_pass(&Default::default()));
        enc.copy_buffer_to_buffer(&self.sums, 0, &self.readback, 0, 4 * N_SUMS as u64);
        self.gpu.queue.submit([enc.finish()]);
        let v: Vec<f32> = bytemuck::pod_collect_to_vec(&map_read(&self.gpu, &self.readback)?);
        let mut out = [0.0f64; N_SUMS];
        for (o, x) in out.iter_mut().zip(&v) {
            *o = *x as f64;
        }
        Ok(Sums::unpack(&out))
    }

    /// Tracks the frame set by [`Tracker::set_frame`] / [`Tracker::set_frame_device`] against
    /// `model`, starting from `initial` (usually the previous frame's pose).
    pub fn track(&self, model: &ModelMaps, initial: &Pose) -> Result<TrackReport> {
        run_icp(&self.params, initial, |l, est| self.reduce(l, model, est))
    }
}

/// The ICP loop shared by the GPU tracker and the CPU reference: `reduce(level, estimate)`
/// gives an iteration's sums; levels coarse to fine, the checks of [`TrackFailure`].
pub fn run_icp(params: &IcpParams, initial: &Pose, mut reduce: impl FnMut(usize, &Pose) -> Result<Sums>) -> Result<TrackReport> {
    let mut est = *initial;
    let mut report = TrackReport { pose: *initial, failure: None, inliers: 0, valid: 0, rmse: 0.0, iterations: 0 };
    let fail = |mut r: TrackReport, f: TrackFailure| {
        r.pose = *initial;
        r.failure = Some(f);
        Ok(r)
    };
    for l in (0..LEVELS).rev() {
        for _ in 0..params.iterations[l] {
            let s = reduce(l, &est)?;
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
        }
    }
    let (translation_m, rotation_deg) = pose_distance(initial, &est);
    if translation_m > params.max_translation || rotation_deg > params.max_rotation_deg {
        return fail(report, TrackFailure::TooFar { translation_m, rotation_deg });
    }
    report.pose = est;
    Ok(report)
}

fn tv(v: &wgpu::TextureView) -> wgpu::BindingResource<'_> {
    wgpu::BindingResource::TextureView(v)
}

fn groups_of(n: u32) -> u32 {
    groups(n, 8)
}

/// The plain CPU version of the tracking kernels: the same f32 expressions in the same order,
/// sums accumulated in f64.
pub mod reference {
    use super::*;
    use crate::fusion::reference::{rotate, transform, Mat4};

    fn valid_depth(d: f32, p: &IcpParams) -> bool {
        d.is_finite() && d > 0.0 && d >= p.depth_min && d <= p.depth_max
    }

    /// Level 0: the bilateral filter (see `shaders/fusion_icp.wgsl`).
    pub fn bilateral(depth: &[f32], w: usize, h: usize, p: &IcpParams) -> Vec<f32> {
        let r = p.filter_radius as i32;
        let mut out = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let d0 = depth[y * w + x];
                if !valid_depth(d0, p) {
                    continue;
                }
                let ss = p.sigma_space;
                let sd = p.sigma_depth * d0;
                let is2 = 1.0 / (2.0 * ss * ss);
                let id2 = 1.0 / (2.0 * sd * sd);
                let (mut num, mut den) = (0.0f32, 0.0f32);
                for dy in -r..=r {
                    let yy = y as i32 + dy;
                    if yy < 0 || yy >= h as i32 {
                        continue;
                    }
                    for dx in -r..=r {
                        let xx = x as i32 + dx;
                        if xx < 0 || xx >= w as i32 {
                            continue;
                        }
                        let d = depth[yy as usize * w + xx as usize];
                        if !valid_depth(d, p) {
                            continue;
                        }
                        let dz = d - d0;
                        let wt = (-((dx * dx + dy * dy) as f32) * is2 - dz * dz * id2).exp();
                        num += wt * d;
                        den += wt;
                    }
                }
                out[y * w + x] = num / den;
            }
        }
        out
    }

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

    /// A level's vertex and normal maps (texels as the kernel writes them).
    pub fn vertex_normal(depth: &[f32], k: &Intrinsics) -> (Vec<[f32; 4]>, Vec<[f32; 4]>) {
        let cam = Camera32::from(k);
        let (w, h) = (cam.width, cam.height);
        let vertex = |x: usize, y: usize| -> [f32; 4] {
            let d = depth[y * w + x];
            if d <= 0.0 {
                return [0.0; 4];
            }
            let rx = (x as f32 - cam.cx) / cam.fx;
            let ry = (y as f32 - cam.cy) / cam.fy;
            [rx * d, ry * d, d, 1.0]
        };
        let mut vs = vec![[0.0f32; 4]; w * h];
        let mut ns = vec![[0.0f32; 4]; w * h];
        for y in 0..h {
            for x in 0..w {
                let v0 = vertex(x, y);
                vs[y * w + x] = v0;
                if v0[3] == 0.0 || x + 1 >= w || y + 1 >= h {
                    continue;
                }
                let (vx, vy) = (vertex(x + 1, y), vertex(x, y + 1));
                if vx[3] == 0.0 || vy[3] == 0.0 {
                    continue;
                }
                let a = [vy[0] - v0[0], vy[1] - v0[1], vy[2] - v0[2]];
                let b = [vx[0] - v0[0], vx[1] - v0[1], vx[2] - v0[2]];
                let c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
                let len = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
                if len > 0.0 {
                    ns[y * w + x] = [c[0] / len, c[1] / len, c[2] / len, 1.0];
                }
            }
        }
        (vs, ns)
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
}
