//! The paper's reconstruction experiment on a synthetic stereo video with exact ground truth
//! (`examples/synth_stereo.rs` writes it; `scripts/experiment.sh` runs everything): the same
//! frames fused from
//!   (a) the exact depth,
//!   (b) the network's refined disparity with the occlusion mask and the occlusion and
//!       view-angle weights (the paper's system), and each term alone,
//!   (c) the refined disparity without any of them,
//!   (d) the unrefined disparity d3 (the network before its refinement stage),
//!   (e) OpenCV SGBM's disparity (when SEQ/sgbm/ holds it: weights-tools/sgbm_sequence.py),
//!   (f) the paper's system with the network's confidence (`Output::confidence`) as a mask and a
//!       weight, (g) with the left-right check (the network's own right view), and both,
//! each at the ground-truth poses and tracked by ICP from the first frame's pose; scored by the
//! point-to-plane RMSE, accuracy, completeness and F-score against the part of the ground-truth
//! mesh the video saw, and the trajectory error (ATE). Also the single-frame surface-normal error
//! of each disparity map (the paper's supplementary metric) and its EPE and bad-3.
//!
//! `cargo run --release --example reconstruction_experiment -- SEQ [--out SEQ/experiment] [--voxel 0.02]`
//!
//! The network runs once per frame (`InferOptions { all_heads, confidence }` gives the refined
//! disparity, the occlusion, d3 of both views and the confidence in one pass); its outputs are
//! kept in OUT/network/ and reused on a second run. `--confidence-mask T` and `--lr-check PX`
//! set (f)-(g)'s thresholds (chosen on room seed 101: docs/usage.md). Writes OUT/results.md
//! (the tables), OUT/results.json, OUT/meshes/*.ply, the tracked runs' trajectories
//! OUT/meshes/*-icp.txt (TUM format), the shaded raycasts OUT/previews/*.png and OUT/meshes.png
//! (a 3 x 2 panel: exact depth, paper, no weights / d3, SGBM, ICP paper).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use clap::Parser;
use drnet_wgpu::fusion::metrics::{evaluate_meshes, normal_error, visible_part, MeshMetrics, MetricOptions, NormalError, TriangleBvh};
use drnet_wgpu::fusion::frame::{preview, write_preview_png};
use drnet_wgpu::fusion::sequence::{StereoOptions, StereoSequence};
use drnet_wgpu::fusion::depth::DepthParams;
use drnet_wgpu::fusion::trajectory::{ate, Ate};
use drnet_wgpu::fusion::icp::LEVELS;
use drnet_wgpu::fusion::{NetworkMaps, Pose, PreviewMode, Reconstruction, ReconstructionParams, TsdfParams};
use drnet_wgpu::io::{read_pfm, read_pfm_map, write_pfm_map, FloatMap};
use drnet_wgpu::{Engine, Gpu, InferOptions};
use serde::Serialize;

#[derive(Parser)]
#[command(about = "The reconstruction experiment: GT depth, refined + weights, plain, d3, SGBM; GT poses and ICP")]
struct Args {
    /// The stereo video folder (examples/synth_stereo.rs)
    seq: PathBuf,
    /// Output folder [default: SEQ/experiment]
    #[arg(long)]
    out: Option<PathBuf>,
    /// Weight file
    #[arg(long, default_value = "weights/drnet-default.safetensors")]
    weights: PathBuf,
    /// Voxel edge, metres
    #[arg(long, default_value_t = 0.02)]
    voxel: f32,
    /// Truncation, metres [default: 4 voxels]
    #[arg(long)]
    truncation: Option<f32>,
    /// F-score distance, metres [default: the voxel]
    #[arg(long)]
    tau: Option<f64>,
    /// Depth range fused, metres
    #[arg(long, default_value_t = 0.3)]
    depth_min: f32,
    #[arg(long, default_value_t = 5.0)]
    depth_max: f32,
    /// Use at most N frames
    #[arg(long)]
    frames: Option<usize>,
    /// Only these configurations (comma-separated slugs, e.g. gt,paper,plain)
    #[arg(long)]
    only: Option<String>,
    /// (f): pixels whose confidence is under this are not fused
    #[arg(long, default_value_t = CONFIDENCE_MASK)]
    confidence_mask: f32,
    /// (g): pixels whose views disagree by more than this (px) are not fused
    #[arg(long, default_value_t = LR_CHECK)]
    lr_check: f32,
    /// Tracking: start each frame from a constant-velocity prediction (ReconstructionParams::constant_velocity)
    #[arg(long)]
    constant_velocity: bool,
    /// Tracking: the normal gate, degrees [default: IcpParams::for_voxel's]
    #[arg(long)]
    angle_gate: Option<f32>,
    /// Tracking: the distance gate at the finest level, metres [default: IcpParams::for_voxel's]
    #[arg(long)]
    distance_gate: Option<f32>,
    /// Tracking: the photometric term's weight (IcpParams::photometric_weight; 0: the geometry alone)
    #[arg(long, default_value_t = drnet_wgpu::fusion::icp::STEREO_PHOTOMETRIC_WEIGHT)]
    photometric: f32,
    /// Tracking: the photometric gate (IcpParams::photometric_gate)
    #[arg(long)]
    photometric_gate: Option<f32>,
    /// Tracking: the photometric pass's iterations per level, finest first, e.g. 6,10,20
    /// (IcpParams::photometric_iterations)
    #[arg(long, value_delimiter = ',', value_name = "N,N,N")]
    photometric_iterations: Option<Vec<u32>>,
}

/// The thresholds of (f) and (g) (chosen on room seed 101, not the experiment's: docs/usage.md,
/// "Confidence and the left-right check"; held-out rooms: docs/reconstruction.md).
const CONFIDENCE_MASK: f32 = 0.5;
const LR_CHECK: f32 = 1.0;

/// Where a configuration's depth comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    GtDepth,
    Refined,
    D3,
    Sgbm,
}

#[derive(Clone, Copy)]
struct Config {
    slug: &'static str,
    name: &'static str,
    source: Source,
    mask: bool,
    occlusion_weight: bool,
    angle_weight: bool,
    /// The confidence as a mask (at --confidence-mask) and as a weight.
    confidence: bool,
    /// The left-right check (at --lr-check).
    lr: bool,
}

const fn cfg(slug: &'static str, name: &'static str, source: Source, mask: bool, occlusion_weight: bool, angle_weight: bool) -> Config {
    Config { slug, name, source, mask, occlusion_weight, angle_weight, confidence: false, lr: false }
}

const PAPER: Config = cfg("paper", "(b) refined + occlusion mask + occlusion & view-angle weights", Source::Refined, true, true, true);

const CONFIGS: &[Config] = &[
    cfg("gt", "(a) exact depth", Source::GtDepth, false, false, false),
    PAPER,
    cfg("mask", "(b1) refined + occlusion mask", Source::Refined, true, false, false),
    cfg("occw", "(b2) refined + occlusion mask + occlusion weight", Source::Refined, true, true, false),
    cfg("angle", "(b3) refined + view-angle weight", Source::Refined, false, false, true),
    cfg("plain", "(c) refined, no mask, no weights", Source::Refined, false, false, false),
    cfg("d3", "(d) unrefined d3, no weights", Source::D3, false, false, false),
    cfg("sgbm", "(e) OpenCV SGBM, no weights", Source::Sgbm, false, false, false),
    Config { slug: "conf", name: "(f) the paper's system + confidence mask and weight", confidence: true, ..PAPER },
    Config { slug: "lr", name: "(g) the paper's system + left-right check", lr: true, ..PAPER },
    Config { slug: "conf-lr", name: "(h) the paper's system + confidence + left-right check", confidence: true, lr: true, ..PAPER },
];

/// One frame's inputs, loaded once.
struct Frame {
    timestamp: f64,
    pose: Pose,
    rgb: Vec<f32>,
    gt_depth: Vec<f32>,
    gt_disp: Vec<f32>,
    gt_normal: Vec<[f32; 3]>,
    gt_occluded: Vec<bool>,
    refined: Vec<f32>,
    occlusion: Vec<f32>,
    d3: Vec<f32>,
    /// d3's right view, for the left-right check.
    d3_right: Vec<f32>,
    confidence: Vec<f32>,
    sgbm: Option<Vec<f32>>,
}

#[derive(Serialize)]
struct Row {
    slug: String,
    name: String,
    poses: String,
    fused: usize,
    skipped: usize,
    metrics: MeshMetrics,
    /// Median and 90th percentile of the vertices' point-to-plane distances (metres).
    p2p_median_m: f64,
    p2p_p90_m: f64,
    ate: Option<Ate>,
    seconds: f64,
}

#[derive(Serialize)]
struct DisparityRow {
    source: String,
    epe_px: f64,
    bad3: f64,
    valid: f64,
    normal_all: NormalError,
    normal_common: NormalError,
    normal_frame0: NormalError,
    normal_raw: NormalError,
}

/// A disparity map of a frame.
type DisparityOf = Box<dyn Fn(&Frame) -> Vec<f32>>;

fn finite_or_zero(v: Vec<f32>) -> Vec<f32> {
    v.into_iter().map(|x| if x.is_finite() && x > 0.0 { x } else { 0.0 }).collect()
}

fn main() {
    let a = Args::parse();
    if let Err(e) = run(&a) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run(a: &Args) -> drnet_wgpu::Result<()> {
    let seq = StereoSequence::open(&a.seq, &StereoOptions::default())?;
    let out = a.out.clone().unwrap_or_else(|| a.seq.join("experiment"));
    for d in ["network", "meshes", "previews"] {
        std::fs::create_dir_all(out.join(d)).map_err(|e| drnet_wgpu::Error::Io { path: out.join(d), source: e })?;
    }
    let k = seq.camera.intrinsics;
    let n = a.frames.unwrap_or(seq.len()).min(seq.len());
    let gpu = Arc::new(Gpu::from_env()?);
    println!("sequence {} ({n} of {} frames, {}x{}, baseline {} m); adapter {}", a.seq.display(), seq.len(), k.width, k.height, seq.camera.baseline, gpu.describe());

    // the network, once per frame, cached
    let mut engine: Option<Engine> = None;
    let mut frames = Vec::new();
    let mut net_s = Vec::new();
    for i in 0..n {
        let f = &seq.frames[i];
        let stem = Path::new(&f.name).file_stem().unwrap().to_string_lossy().into_owned();
        let cache = |what: &str| out.join("network").join(format!("{stem}-{what}.pfm"));
        let (l, r) = seq.load(i)?;
        if !["refined", "occlusion", "d3", "d3-right", "confidence"].iter().all(|w| cache(w).is_file()) {
            let e = match &mut engine {
                Some(e) => e,
                None => engine.insert(Engine::from_file(gpu.clone(), &a.weights)?),
            };
            let t = Instant::now();
            let o = e.infer(&l, &r, &InferOptions { all_heads: true, confidence: true, ..Default::default() })?;
            net_s.push(t.elapsed().as_secs_f64());
            let map = |data: Vec<f32>| FloatMap { width: k.width as usize, height: k.height as usize, data };
            let plane = (k.width * k.height) as usize;
            write_pfm_map(cache("refined"), &map(o.disparity.clone()))?;
            write_pfm_map(cache("occlusion"), &map(o.occlusion.clone().unwrap_or_else(|| vec![0.0; plane])))?;
            let d3 = &o.heads[&drnet_wgpu::model::GraphOutput::Disp3];
            write_pfm_map(cache("d3"), &map(d3[..plane].to_vec()))?;
            write_pfm_map(cache("d3-right"), &map(d3[plane..].to_vec()))?;
            write_pfm_map(cache("confidence"), &map(o.confidence.clone().unwrap_or_default()))?;
            eprint!("\rnetwork: frame {}/{n} ({:.1} s)", i + 1, net_s.last().unwrap());
        }
        let gt = |sub: &str, ext: &str| a.seq.join("gt").join(sub).join(format!("{stem}.{ext}"));
        let normal = read_pfm(gt("normal", "pfm"))?;
        let occ = image::open(gt("occlusion", "png")).map_err(|e| drnet_wgpu::Error::Image { path: gt("occlusion", "png"), message: e.to_string() })?.to_luma8();
        let sgbm_path = a.seq.join("sgbm").join(format!("{stem}.pfm"));
        frames.push(Frame {
            timestamp: f.timestamp,
            pose: f.pose.ok_or_else(|| drnet_wgpu::Error::InvalidArgument("the experiment needs poses.txt".into()))?,
            rgb: l.data,
            gt_depth: finite_or_zero(read_pfm_map(gt("depth", "pfm"))?.data),
            gt_disp: finite_or_zero(read_pfm_map(gt("disparity", "pfm"))?.data),
            gt_normal: normal.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            gt_occluded: occ.pixels().map(|p| p.0[0] > 127).collect(),
            refined: read_pfm_map(cache("refined"))?.data,
            occlusion: read_pfm_map(cache("occlusion"))?.data,
            d3: read_pfm_map(cache("d3"))?.data,
            d3_right: read_pfm_map(cache("d3-right"))?.data,
            confidence: read_pfm_map(cache("confidence"))?.data,
            sgbm: sgbm_path.is_file().then(|| read_pfm_map(&sgbm_path).map(|m| finite_or_zero(m.data))).transpose()?,
        });
    }
    if !net_s.is_empty() {
        eprintln!();
        println!("network: {} frames, {:.1} s a frame (median)", net_s.len(), median(&mut net_s.clone()));
    }
    let have_sgbm = frames.iter().all(|f| f.sgbm.is_some());

    // the disparity maps themselves: EPE, bad-3, normal error
    let fb = (k.fx * seq.camera.baseline) as f32;
    let to_depth = |d: &[f32]| -> Vec<f32> { d.iter().map(|&x| if x.is_finite() && x > 0.0 { fb / (x + seq.camera.doffs as f32) } else { 0.0 }).collect() };
    let mut disp_rows = Vec::new();
    // KinectFusion's normals: of the bilateral-filtered depth, the tracker's filter
    let icp = drnet_wgpu::fusion::icp::IcpParams { depth_min: a.depth_min, depth_max: a.depth_max, ..drnet_wgpu::fusion::icp::IcpParams::for_voxel(a.voxel) };
    let sources: Vec<(&str, DisparityOf)> = {
        let mut v: Vec<(&str, DisparityOf)> = vec![
            ("exact", Box::new(|f: &Frame| f.gt_disp.clone())),
            ("refined", Box::new(|f: &Frame| f.refined.clone())),
            ("d3 (unrefined)", Box::new(|f: &Frame| f.d3.clone())),
        ];
        if have_sgbm {
            v.push(("SGBM (valid pixels)", Box::new(|f: &Frame| f.sgbm.clone().unwrap_or_default())));
        }
        v
    };
    // pixels every source has a disparity for, not occluded in the right view
    let common: Vec<Vec<bool>> = frames
        .iter()
        .map(|f| {
            let maps: Vec<Vec<f32>> = sources.iter().map(|(_, s)| s(f)).collect();
            (0..f.gt_disp.len()).map(|i| !f.gt_occluded[i] && f.gt_disp[i] > 0.0 && maps.iter().all(|m| m[i] > 0.0)).collect()
        })
        .collect();
    for (name, src) in &sources {
        let (mut err, mut bad, mut valid, mut total) = (0.0f64, 0usize, 0usize, 0usize);
        let (mut all_n, mut com_n, mut raw_n) = (Vec::new(), Vec::new(), Vec::new());
        for (f, cm) in frames.iter().zip(&common) {
            let d = src(f);
            let depth = to_depth(&d);
            for ((&x, &g), &occluded) in d.iter().zip(&f.gt_disp).zip(&f.gt_occluded) {
                if g > 0.0 && !occluded {
                    total += 1;
                    if x.is_finite() && x > 0.0 {
                        valid += 1;
                        let e = (x - g).abs() as f64;
                        err += e;
                        bad += (e > 3.0) as usize;
                    }
                }
            }
            let nonocc: Vec<bool> = f.gt_occluded.iter().map(|o| !o).collect();
            all_n.push(normal_error(&depth, &f.gt_normal, &k, Some(&nonocc), Some(&icp))?);
            com_n.push(normal_error(&depth, &f.gt_normal, &k, Some(cm), Some(&icp))?);
            raw_n.push(normal_error(&depth, &f.gt_normal, &k, Some(&nonocc), None)?);
        }
        let pool = |v: &[NormalError]| {
            let px: usize = v.iter().map(|e| e.pixels).sum();
            let w = |f: fn(&NormalError) -> f64| v.iter().filter(|e| e.pixels > 0).map(|e| f(e) * e.pixels as f64).sum::<f64>() / px.max(1) as f64;
            NormalError { mean_deg: w(|e| e.mean_deg), median_deg: w(|e| e.median_deg), within_10_deg: w(|e| e.within_10_deg), pixels: px }
        };
        disp_rows.push(DisparityRow {
            source: name.to_string(),
            epe_px: err / valid.max(1) as f64,
            bad3: bad as f64 / valid.max(1) as f64,
            valid: valid as f64 / total.max(1) as f64,
            normal_all: pool(&all_n),
            normal_common: pool(&com_n),
            normal_frame0: all_n[0],
            normal_raw: pool(&raw_n),
        });
    }

    // the part of the GT mesh the video saw
    let gt_mesh = drnet_wgpu::io::read_ply(a.seq.join("gt_mesh.ply"))?;
    let views: Vec<(&[f32], Pose)> = frames.iter().map(|f| (f.gt_depth.as_slice(), f.pose)).collect();
    let gt_seen = visible_part(&gt_mesh, &views, &k, 0.01, a.depth_max as f64);
    drnet_wgpu::io::write_mesh_ply(out.join("gt_seen.ply"), &gt_seen, drnet_wgpu::io::PlyFormat::BinaryLittleEndian)?;
    println!("ground truth: {} of {} triangles seen by the video", gt_seen.triangles.len(), gt_mesh.triangles.len());

    let tau = a.tau.unwrap_or(a.voxel as f64);
    let gt_bvh = TriangleBvh::from_mesh(&gt_seen);
    // each vertex's distance to the plane of its nearest ground-truth triangle (the RMSE's terms)
    let p2p = |m: &drnet_wgpu::fusion::Mesh| -> Vec<f64> {
        let mut d: Vec<f64> = m
            .positions
            .iter()
            .filter_map(|p| {
                let q = p.map(|v| v as f64);
                let nr = gt_bvh.nearest(q)?;
                let t = gt_seen.triangles[nr.triangle as usize].map(|i| gt_seen.positions[i as usize].map(|v| v as f64));
                let (e1, e2) = ([t[1][0] - t[0][0], t[1][1] - t[0][1], t[1][2] - t[0][2]], [t[2][0] - t[0][0], t[2][1] - t[0][1], t[2][2] - t[0][2]]);
                let n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
                let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                Some(if l > 0.0 { ((q[0] - t[0][0]) * n[0] + (q[1] - t[0][1]) * n[1] + (q[2] - t[0][2]) * n[2]).abs() / l } else { nr.distance })
            })
            .collect();
        d.sort_by(f64::total_cmp);
        d
    };
    let tsdf = TsdfParams { voxel_size: a.voxel, truncation: a.truncation.unwrap_or(4.0 * a.voxel), depth_min: a.depth_min, depth_max: a.depth_max, weight_cap: 64.0, block_budget: 1 << 17 };
    let only: Option<Vec<&str>> = a.only.as_deref().map(|s| s.split(',').collect());
    // the view of the figure: the middle frame's pose
    let fig_pose = frames[frames.len() / 2].pose;
    let mut rows = Vec::new();
    let mut panels: Vec<(String, Vec<u8>)> = Vec::new();
    for c in CONFIGS {
        if only.as_ref().is_some_and(|o| !o.contains(&c.slug)) || (c.source == Source::Sgbm && !have_sgbm) {
            continue;
        }
        for tracked in [false, true] {
            let t = Instant::now();
            let depth = DepthParams {
                baseline: seq.camera.baseline,
                doffs: seq.camera.doffs,
                depth_min: a.depth_min,
                depth_max: a.depth_max,
                max_disparity: 0.95 * 96.0,
                occlusion_mask: c.mask.then_some(0.5),
                occlusion_weight: c.occlusion_weight,
                angle_weight: c.angle_weight,
                confidence_mask: c.confidence.then_some(a.confidence_mask),
                confidence_weight: c.confidence,
                // the refined disparity against d3's right view, on the device
                lr_check: c.lr.then_some(a.lr_check),
            };
            let mut params = ReconstructionParams { constant_velocity: a.constant_velocity, ..ReconstructionParams::new(tsdf, depth) };
            params.icp.angle_gate_deg = a.angle_gate.unwrap_or(params.icp.angle_gate_deg);
            params.icp.distance_gate = a.distance_gate.unwrap_or(params.icp.distance_gate);
            params.icp.photometric_weight = a.photometric;
            params.icp.photometric_gate = a.photometric_gate.unwrap_or(params.icp.photometric_gate);
            if let Some(it) = &a.photometric_iterations {
                params.icp.photometric_iterations = it.as_slice().try_into().map_err(|_| drnet_wgpu::Error::InvalidArgument(format!("--photometric-iterations: {} values, one per pyramid level ({LEVELS}) needed", it.len())))?;
            }
            let mut rec = Reconstruction::new(gpu.clone(), &k, params)?;
            for (i, f) in frames.iter().enumerate() {
                let pose = (!tracked || i == 0).then_some(f.pose);
                let occlusion = depth.uses_occlusion().then_some(f.occlusion.as_slice());
                let confidence = depth.uses_confidence().then_some(f.confidence.as_slice());
                let disparity_right = depth.uses_right().then_some(f.d3_right.as_slice());
                let net = |disparity| NetworkMaps { disparity, occlusion, confidence, disparity_right };
                match c.source {
                    Source::GtDepth => rec.add_depth_frame(&f.gt_depth, Some(&f.rgb), f.timestamp, pose)?,
                    Source::Refined => rec.add_disparity_frame(net(&f.refined), Some(&f.rgb), f.timestamp, pose)?,
                    Source::D3 => rec.add_disparity_frame(NetworkMaps { disparity: &f.d3, ..Default::default() }, Some(&f.rgb), f.timestamp, pose)?,
                    Source::Sgbm => rec.add_disparity_frame(NetworkMaps { disparity: f.sgbm.as_deref().unwrap_or_default(), ..Default::default() }, Some(&f.rgb), f.timestamp, pose)?,
                };
            }
            let poses = if tracked { "ICP" } else { "GT" };
            let mesh = rec.mesh(&Default::default())?;
            let tag = format!("{}-{}", c.slug, poses.to_lowercase());
            drnet_wgpu::io::write_mesh_ply(out.join("meshes").join(format!("{tag}.ply")), &mesh, drnet_wgpu::io::PlyFormat::BinaryLittleEndian)?;
            let maps = rec.raycast(&k, &fig_pose)?;
            write_preview_png(out.join("previews").join(format!("{tag}.png")), &maps, PreviewMode::Shaded)?;
            panels.push((tag.clone(), preview(&maps, PreviewMode::Shaded)));
            let metrics = evaluate_meshes(&mesh, &gt_seen, &MetricOptions { tau, ..Default::default() })?;
            let d = p2p(&mesh);
            let (p2p_median_m, p2p_p90_m) = (d[d.len() / 2], d[d.len() * 9 / 10]);
            let traj = rec.trajectory();
            if tracked {
                drnet_wgpu::fusion::trajectory::write_tum(out.join("meshes").join(format!("{tag}.txt")), &traj)?;
            }
            let gt_traj: Vec<_> = seq.ground_truth().into_iter().take(n).collect();
            let ate = if tracked && traj.len() >= 3 { Some(ate(&traj, &gt_traj, 0.005)?) } else { None };
            let skipped = rec.frames().iter().filter(|f| f.failure().is_some()).count();
            println!(
                "{:<62} {:>3}: RMSE {:6.1} mm (median {:5.1}, 90 % {:6.1}), acc {:6.1} mm, comp {:6.1} mm, F@{:.0}mm {:5.1} %{}{}",
                c.name,
                poses,
                metrics.point_to_plane_rmse_m * 1e3,
                p2p_median_m * 1e3,
                p2p_p90_m * 1e3,
                metrics.accuracy_m * 1e3,
                metrics.completeness_m * 1e3,
                tau * 1e3,
                100.0 * metrics.f_score,
                ate.as_ref().map_or(String::new(), |a| format!(", ATE {:.1} mm", a.rmse * 1e3)),
                if skipped > 0 { format!(", {skipped} frames not tracked") } else { String::new() }
            );
            rows.push(Row { slug: c.slug.into(), name: c.name.into(), poses: poses.into(), fused: rec.trajectory().len(), skipped, metrics, p2p_median_m, p2p_p90_m, ate, seconds: t.elapsed().as_secs_f64() });
        }
    }

    // the figure: exact depth, paper, plain / d3, SGBM, paper with ICP (GT poses unless said);
    // the shaded raycasts are grey, so 8-bit grey (a third of the file)
    let (w, h) = (k.width, k.height);
    let order = ["gt-gt", "paper-gt", "plain-gt", "d3-gt", "sgbm-gt", "paper-icp"];
    let mut fig = image::GrayImage::new(3 * w, 2 * h);
    for (slot, tag) in order.iter().enumerate() {
        if let Some((_, px)) = panels.iter().find(|(t, _)| t == tag) {
            let (ox, oy) = ((slot as u32 % 3) * w, (slot as u32 / 3) * h);
            for y in 0..h {
                for x in 0..w {
                    let i = 3 * (y * w + x) as usize;
                    fig.put_pixel(ox + x, oy + y, image::Luma([px[i]]));
                }
            }
        }
    }
    fig.save(out.join("meshes.png")).map_err(|e| drnet_wgpu::Error::Image { path: out.join("meshes.png"), message: e.to_string() })?;

    // the tables
    let mut md = String::new();
    md.push_str(&format!(
        "Sequence: {} frames of {}x{}, baseline {} m; depth fused {}-{} m, voxel {} mm, truncation {} mm; scored against the {} of {} ground-truth triangles the video saw within that range, F-score at {:.0} mm.\n\n",
        n, k.width, k.height, seq.camera.baseline, a.depth_min, a.depth_max, a.voxel * 1e3, tsdf.truncation * 1e3, gt_seen.triangles.len(), gt_mesh.triangles.len(), tau * 1e3
    ));
    md.push_str("| depth fused | poses | RMSE (mm) | median / 90 % (mm) | accuracy (mm) | completeness (mm) | precision | recall | F-score | ATE (mm) | frames not tracked |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &rows {
        let m = &r.metrics;
        md.push_str(&format!(
            "| {} | {} | {:.1} | {:.1} / {:.1} | {:.1} | {:.1} | {:.1} % | {:.1} % | {:.1} % | {} | {} |\n",
            r.name,
            r.poses,
            m.point_to_plane_rmse_m * 1e3,
            r.p2p_median_m * 1e3,
            r.p2p_p90_m * 1e3,
            m.accuracy_m * 1e3,
            m.completeness_m * 1e3,
            100.0 * m.precision,
            100.0 * m.recall,
            100.0 * m.f_score,
            r.ate.as_ref().map_or("-".to_string(), |a| format!("{:.1}", a.rmse * 1e3)),
            if r.poses == "GT" { "-".to_string() } else { r.skipped.to_string() }
        ));
    }
    md.push_str("\nThe disparity maps (pixels not occluded in the right view): EPE and bad-3 over the pixels each has; the surface-normal error (normals as KinectFusion makes them: the bilateral-filtered depth, the cross product of the differences to the right and lower neighbours; against the exact normals) over those pixels, over the pixels all have (\"common\"), of frame 0 alone, and of the unfiltered depth.\n\n");
    md.push_str("| disparity | valid | EPE (px) | bad-3 | normal error mean / median (deg) | within 10 deg | common pixels: mean / median (deg) | frame 0: mean / median (deg) | unfiltered: mean / median (deg) |\n|---|---|---|---|---|---|---|---|---|\n");
    for d in &disp_rows {
        md.push_str(&format!(
            "| {} | {:.1} % | {:.2} | {:.1} % | {:.1} / {:.1} | {:.1} % | {:.1} / {:.1} | {:.1} / {:.1} | {:.1} / {:.1} |\n",
            d.source,
            100.0 * d.valid,
            d.epe_px,
            100.0 * d.bad3,
            d.normal_all.mean_deg,
            d.normal_all.median_deg,
            100.0 * d.normal_all.within_10_deg,
            d.normal_common.mean_deg,
            d.normal_common.median_deg,
            d.normal_frame0.mean_deg,
            d.normal_frame0.median_deg,
            d.normal_raw.mean_deg,
            d.normal_raw.median_deg
        ));
    }
    print!("\n{md}");
    std::fs::write(out.join("results.md"), &md).map_err(|e| drnet_wgpu::Error::Io { path: out.join("results.md"), source: e })?;
    let j = serde_json::json!({"frames": n, "width": k.width, "height": k.height, "baseline_m": seq.camera.baseline, "voxel_m": a.voxel, "tau_m": tau, "fusion": rows, "disparity": disp_rows, "network_s_per_frame": if net_s.is_empty() { None } else { Some(median(&mut net_s)) }});
    std::fs::write(out.join("results.json"), serde_json::to_string_pretty(&j).unwrap()).map_err(|e| drnet_wgpu::Error::Io { path: out.join("results.json"), source: e })?;
    println!("wrote {}, results.json, meshes.png, meshes/, previews/", out.join("results.md").display());
    Ok(())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
