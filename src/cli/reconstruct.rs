//! `drnet-wgpu reconstruct`: a stereo video (or an RGB-D sequence) into a mesh and a trajectory:
//! the network's depth and occlusion per frame, ICP tracking against the model, TSDF fusion on
//! the GPU, marching cubes; frames per second and ms per stage.

use std::path::PathBuf;
use std::time::Instant;

use drnet_wgpu::fusion::frame::write_preview_png;
use drnet_wgpu::fusion::icp::IcpParams;
use drnet_wgpu::fusion::rgbd::{write_depth_png, RgbdOptions};
use drnet_wgpu::fusion::trajectory::{write_tum, StampedPose, DEFAULT_MAX_DT};
use drnet_wgpu::fusion::{FrameOutcome, Input, MeshParams, Poses, PreviewMode, Reconstruction, ReconstructionParams, StageMs, TsdfParams};
use drnet_wgpu::io::{self, FloatMap, PlyFormat};
use drnet_wgpu::{Engine, Gpu};
use serde_json::json;

use super::{answer_desc, check_out_file, ensure_out_dir, mib, note, prepare_out_dir, progress_bar, CliError, CliResult, MemoryTrace};

const ABOUT: &str = "Reconstruct a stereo video (or an RGB-D sequence) into a mesh and a camera trajectory: network depth, ICP tracking, TSDF fusion on the GPU";

const LONG_ABOUT: &str = "\
Turns a rectified stereo video into a 3D model as the paper's system does: per frame the network's
refined disparity and occlusion map become depth (z = fx B / (d + doffs)) and fusion weights
(1 - occlusion probability, times the network's confidence, times the cosine between the depth
map's normal and the ray; occluded or low-confidence pixels, over the network's maximum disparity
or outside the depth range are not fused; with --lr-check also those failing the left-right
check), all on the GPU; the camera is tracked by KinectFusion's point-to-plane ICP against the
model raycast from the previous pose (3-level pyramid, 10/5/4 iterations at most, the finest level
stopping once converged, distance and normal-angle gates; the model raycast at half the frame's
resolution, --model-level);
the frame is fused into a sparse TSDF volume. A frame that fails to track is reported and skipped.

The SEQUENCE folder holds left/ and right/ (PNG or JPEG, paired by file name), camera.txt (fx fy cx
cy width height baseline, metres) or Middlebury calib.txt, and optionally poses.txt (TUM, one line
per frame in name order). With --rgbd it is a TUM RGB-D folder instead (rgb.txt, depth.txt,
camera.txt, optionally groundtruth.txt) and the depth comes from the camera.

The camera is tracked unless --use-poses fuses at the folder's poses (or --poses FILE). When the
folder has poses, tracking starts from the first frame's pose, so the trajectory and the mesh are
in the poses' world, and the trajectory error (ATE) is reported.

Writes OUT/mesh.ply (binary; x y z nx ny nz red green blue), OUT/trajectory.txt (TUM, the fused
frames), OUT/preview.png (the model shaded from the last pose), with --save-depth
OUT/depth/NAME.png (16-bit, 5000 per metre, 0 = not fused) and with --json FILE the run's figures.";

const EXAMPLES: &str = "\
Examples:
  cargo run --release --example synth_stereo -- room        (a synthetic stereo video with its ground truth)
  drnet-wgpu reconstruct room --voxel 0.02 --out recon
  drnet-wgpu eval-mesh recon/mesh.ply room/gt_mesh.ply --tau 0.02
  drnet-wgpu reconstruct room --use-poses --no-occlusion-weight --no-angle-weight --out plain
  drnet-wgpu reconstruct rgbd_dataset_freiburg1_xyz --rgbd --voxel 0.01 --json tracked.json";

#[derive(clap::Args, Debug)]
#[command(about = ABOUT, long_about = LONG_ABOUT, after_help = EXAMPLES)]
pub struct Args {
    /// The sequence folder (a stereo video; with --rgbd a TUM RGB-D folder)
    pub sequence: PathBuf,
    /// Output folder (created if needed)
    #[arg(long, short, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    /// The folder is a TUM RGB-D sequence: fuse the camera's depth (no network)
    #[arg(long)]
    pub rgbd: bool,
    /// Fuse at the folder's poses (poses.txt / groundtruth.txt, or --poses) instead of tracking
    #[arg(long)]
    pub use_poses: bool,
    /// TUM trajectory (camera-to-world) instead of the folder's
    #[arg(long, value_name = "FILE")]
    pub poses: Option<PathBuf>,
    /// Camera file [default: SEQUENCE/camera.txt, else SEQUENCE/calib.txt]
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    #[command(flatten)]
    pub volume: super::VolumeArgs,
    /// ICP distance gate at the finest level, metres [default: 10 mm, or 2.5 voxels when larger]
    #[arg(long, value_name = "M")]
    pub icp_distance: Option<f32>,
    /// ICP normal-angle gate, degrees
    #[arg(long, value_name = "DEG", default_value_t = 20.0)]
    pub icp_angle: f32,
    /// Start tracking each frame from a constant-velocity prediction instead of the previous pose
    #[arg(long)]
    pub constant_velocity: bool,
    /// Weight of the tracker's photometric term (the frames' colour against the last fused
    /// frame's, after the geometric ICP; 0: the geometry alone, KinectFusion's) [default: 0.1 for
    /// a stereo video, 0 for an RGB-D sequence]
    #[arg(long, value_name = "W")]
    pub photometric: Option<f32>,
    /// Resolution of the model raycast each frame to track the next against, as a level of the
    /// tracking pyramid: 0 the frame's (KinectFusion's), 1 half of it, 2 a quarter
    #[arg(long, value_name = "LEVEL", default_value_t = 1, value_parser = clap::value_parser!(u8).range(0..3))]
    pub model_level: u8,
    /// Disparities over this (pixels) are not fused [default: 95 % of the model's maxdisp / scale]
    #[arg(long, value_name = "PX")]
    pub max_disparity: Option<f32>,
    /// Pixels whose occlusion probability is over this are not fused
    #[arg(long, value_name = "P", default_value_t = 0.5)]
    pub occlusion_threshold: f32,
    /// Fuse occluded pixels too (no occlusion mask)
    #[arg(long)]
    pub no_occlusion_mask: bool,
    /// Do not weight by 1 - occlusion probability
    #[arg(long)]
    pub no_occlusion_weight: bool,
    /// Do not weight by the cosine of the view angle
    #[arg(long)]
    pub no_angle_weight: bool,
    /// Pixels whose confidence (the network's share of probability mass within 2 px of its
    /// answer) is under this are not fused [default: 0.6, chosen on rooms the experiment does
    /// not use]
    #[arg(long, value_name = "C")]
    pub confidence_threshold: Option<f32>,
    /// Fuse low-confidence pixels too (no confidence mask)
    #[arg(long)]
    pub no_confidence_mask: bool,
    /// Do not weight by the confidence
    #[arg(long)]
    pub no_confidence_weight: bool,
    /// The left-right check: pixels whose right-view disparity (the network's own, at the
    /// match x - d) differs from theirs by more than this (px), or that have no match, are not
    /// fused [default: off]
    #[arg(long, value_name = "PX")]
    pub lr_check: Option<f32>,
    /// Depth PNG units per metre (--rgbd), instead of the camera file's
    #[arg(long, value_name = "S")]
    pub depth_scale: Option<f64>,
    /// Largest timestamp difference when associating (--rgbd) and matching the trajectory (s)
    #[arg(long, value_name = "S", default_value_t = DEFAULT_MAX_DT)]
    pub max_dt: f64,
    #[command(flatten)]
    pub frames: super::FrameArgs,
    /// Ignore the colour (grey mesh)
    #[arg(long)]
    pub no_color: bool,
    /// Write each frame's fused depth as OUT/depth/NAME.png (16-bit, 5000 per metre)
    #[arg(long)]
    pub save_depth: bool,
    /// Write the run's figures as JSON
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub checkpoints: super::CheckpointArgs,
    #[command(flatten)]
    pub engine: super::EngineArgs,
}

impl Args {
    fn icp(&self, tsdf: &TsdfParams) -> CliResult<IcpParams> {
        let base = IcpParams::for_voxel(tsdf.voxel_size);
        let p = IcpParams {
            distance_gate: self.icp_distance.unwrap_or(base.distance_gate),
            angle_gate_deg: self.icp_angle,
            photometric_weight: self.photometric.unwrap_or(if self.rgbd { 0.0 } else { drnet_wgpu::fusion::icp::STEREO_PHOTOMETRIC_WEIGHT }),
            depth_min: tsdf.depth_min,
            depth_max: tsdf.depth_max,
            ..base
        };
        p.validate().map_err(|e| CliError::usage(format!("--icp-distance / --icp-angle / --photometric: {e}")))?;
        Ok(p)
    }

    /// The reconstruction's parameters: the volume's, ICP's, and for a stereo video the paper's
    /// system fitted to the network ([`ReconstructionParams::for_stereo`]) with the flags'
    /// changes.
    fn params(&self, tsdf: TsdfParams, input: &Input, engine: Option<&Engine>) -> CliResult<ReconstructionParams> {
        let mut params = match (input.stereo_camera(), engine) {
            (Some(camera), Some(engine)) => ReconstructionParams::for_stereo(tsdf, engine, camera),
            _ => ReconstructionParams::for_rgbd(tsdf),
        };
        params.icp = self.icp(&tsdf)?;
        params.color = !self.no_color;
        params.constant_velocity = self.constant_velocity;
        params.model_level = self.model_level as usize;
        if input.stereo_camera().is_some() {
            let depth = &mut params.depth;
            if let Some(d) = self.max_disparity {
                depth.max_disparity = d;
            }
            depth.occlusion_mask = depth.occlusion_mask.filter(|_| !self.no_occlusion_mask).map(|_| self.occlusion_threshold);
            depth.occlusion_weight &= !self.no_occlusion_weight;
            depth.angle_weight &= !self.no_angle_weight;
            depth.confidence_mask = depth.confidence_mask.filter(|_| !self.no_confidence_mask).map(|t| self.confidence_threshold.unwrap_or(t));
            depth.confidence_weight &= !self.no_confidence_weight;
            depth.lr_check = self.lr_check;
        }
        Ok(params)
    }

    fn check(&self) -> CliResult<()> {
        self.frames.check()?;
        self.checkpoints.check()?;
        if !(0.0..=1.0).contains(&self.occlusion_threshold) {
            return Err(CliError::usage(format!("--occlusion-threshold {}: need a probability in [0, 1]", self.occlusion_threshold)));
        }
        if let Some(c) = self.confidence_threshold {
            if !(0.0..=1.0).contains(&c) {
                return Err(CliError::usage(format!("--confidence-threshold {c}: need a confidence in [0, 1]")));
            }
            if self.no_confidence_mask {
                return Err(CliError::usage("--confidence-threshold sets the mask that --no-confidence-mask turns off: give one of them"));
            }
        }
        if self.lr_check.is_some_and(|t| !(t.is_finite() && t >= 0.0)) {
            return Err(CliError::usage("--lr-check must be a number of pixels >= 0"));
        }
        if self.max_disparity.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
            return Err(CliError::usage("--max-disparity must be a positive number of pixels"));
        }
        let network_flags = self.no_occlusion_mask || self.no_occlusion_weight || self.no_angle_weight || self.max_disparity.is_some()
            || self.confidence_threshold.is_some() || self.no_confidence_mask || self.no_confidence_weight || self.lr_check.is_some();
        if self.rgbd && network_flags {
            return Err(CliError::usage("--rgbd fuses the camera's depth: the network's flags (--max-disparity, --no-occlusion-*, --no-angle-weight, --confidence-threshold, --no-confidence-*, --lr-check) do not apply"));
        }
        if !self.rgbd && self.depth_scale.is_some() {
            return Err(CliError::usage("--depth-scale is for --rgbd sequences"));
        }
        Ok(())
    }
}

fn stage_median(frames: &[FrameOutcome], f: impl Fn(&StageMs) -> f64) -> f64 {
    super::median(&frames.iter().map(|o| f(&o.ms)).collect::<Vec<_>>())
}

pub fn run(args: Args) -> CliResult<()> {
    args.check()?;
    let tsdf = args.volume.params()?;
    if let Some(j) = &args.json {
        check_out_file(j, "--json file")?;
    }
    let input = if args.rgbd {
        let opts = RgbdOptions { camera: args.camera.clone(), poses: args.poses.clone(), depth_scale: args.depth_scale, max_dt: args.max_dt, require_poses: args.use_poses };
        Input::rgbd(&args.sequence, &opts)?
    } else {
        Input::stereo(&args.sequence, args.camera.clone(), args.poses.clone())?
    };
    let picked = args.frames.pick(input.len());
    if picked.is_empty() {
        return Err(CliError::usage(format!("{}: no frames to reconstruct", args.sequence.display())));
    }
    let gt = input.ground_truth();
    if args.use_poses && gt.len() < input.len() {
        return Err(CliError::usage(format!("--use-poses: {} has poses for {} of {} frames (give poses.txt, groundtruth.txt or --poses)", input.root().display(), gt.len(), input.len())));
    }
    prepare_out_dir(&args.out)?;
    if args.save_depth {
        prepare_out_dir(&args.out.join("depth"))?;
    }

    // the device, and the network for stereo
    let (gpu, engine) = if args.rgbd {
        (args.engine.device.open()?, None)
    } else {
        super::one_scale(&args.engine.answer, "reconstruct")?;
        let (weights, gpu, engine) = args.engine.load(super::ScaleArg::Fixed(1.0))?;
        say!("weights: {} (maxdisp {}, refinement {}; {})", weights.display(), engine.config().maxdisp, engine.config().refinement, answer_desc(&engine));
        (gpu, Some(engine))
    };
    let params = args.params(tsdf, &input, engine.as_ref())?;
    if engine.as_ref().is_some_and(|e| !e.config().refinement) && !(args.no_occlusion_mask && args.no_occlusion_weight) {
        say!("note: the model has no refinement, so no occlusion map: fusing without the occlusion mask and weight");
    }
    let poses = if args.use_poses { Poses::Given } else { Poses::Track };
    let run_text = run_description(&args, &input, &picked, poses);
    let ckpt_path = args.checkpoints.path(&args.out);
    let mut rec = match args.checkpoints.to_resume(&args.out) {
        Some(p) => {
            let (rec, run) = Reconstruction::resume(gpu.clone(), &input.intrinsics(), params, &p)?;
            if run != run_text {
                return Err(CliError::usage(format!("{}: a checkpoint of another run ({run}); this run is {run_text}: remove it, or run without --resume", p.display())));
            }
            rec
        }
        None => Reconstruction::new(gpu.clone(), &input.intrinsics(), params)?,
    };
    rec.set_timing(true);
    print_setup(&input, picked.len(), &params, &gpu, poses, gt.is_empty());
    let done = rec.frames().len().min(picked.len());
    if done > 0 {
        say!("resuming from {}: {done} of {} frames done, {} fused, {} blocks", ckpt_path.display(), picked.len(), rec.trajectory().len(), rec.volume().block_count());
    }

    let k = input.intrinsics();
    let pb = progress_bar(picked.len() as u64, "reconstruct");
    pb.set_position(done as u64);
    let (mut warned, mut skipped) = (0usize, 0usize);
    let mut memory = MemoryTrace::default();
    let start = Instant::now();
    rec.run(engine.as_ref(), &input, &picked[done..], poses, |rec, out| -> CliResult<()> {
        let (i, name) = (picked[out.index], input.name(picked[out.index]));
        if args.save_depth {
            let d = rec.stereo().read_f32(&rec.stereo().depth)?;
            let map = FloatMap { width: k.width as usize, height: k.height as usize, data: d };
            ensure_out_dir(&args.out.join("depth"))?;
            write_depth_png(args.out.join("depth").join(format!("{name}.png")), &map, 5000.0).map_err(CliError::output)?;
        }
        if let Some(f) = out.failure() {
            skipped += 1;
            note(&pb, &format!("frame {i} ({name}) not tracked, skipped: {f}"));
        }
        if let Some(w) = out.fusion.and_then(|r| r.warning()) {
            warned += 1;
            if warned <= 5 {
                note(&pb, &format!("warning: frame {i} ({name}): {w}"));
            }
        }
        let state = match (out.tracking, out.failure()) {
            (Some(t), None) => format!("tracking ok ({} inliers, {:.1} mm rms)", t.inliers, t.rmse * 1e3),
            (Some(_), Some(_)) => format!("tracking LOST ({skipped} skipped)"),
            (None, _) if poses == Poses::Track => "first frame".to_string(),
            (None, _) => "given pose".to_string(),
        };
        let secs = start.elapsed().as_secs_f64();
        pb.set_message(format!("{:.2} frames/s, {state}", (out.index + 1 - done) as f64 / secs));
        pb.inc(1);
        memory.sample(out.index + 1 - done, picked.len() - done);
        if args.checkpoints.due(out.index + 1, picked.len()) {
            ensure_out_dir(ckpt_path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new(".")))?;
            rec.save(&ckpt_path, &run_text).map_err(CliError::output)?;
        }
        Ok(())
    })?;
    pb.finish_and_clear();
    write_results(&args, &input, &picked, &rec, &gt, start.elapsed().as_secs_f64(), done, &memory)
}

/// The run a checkpoint is of (checked on resume): the sequence, the frames, how poses and
/// depth are read. The reconstruction's own parameters are checked by
/// [`Reconstruction::resume`].
fn run_description(args: &Args, input: &Input, picked: &[usize], poses: Poses) -> String {
    let root = std::fs::canonicalize(input.root()).unwrap_or_else(|_| input.root().to_path_buf());
    format!(
        "reconstruct {}{}; {}; {poses:?}; camera {:?}, poses {:?}, depth scale {:?}, max dt {}, weights {:?}, {:?}",
        if args.rgbd { "--rgbd " } else { "" },
        root.display(),
        args.frames.describe(picked),
        args.camera,
        args.poses,
        args.depth_scale,
        args.max_dt,
        args.engine.weights,
        args.engine.answer
    )
}

/// What the run is about to do: the sequence, the stereo rule, the adapter, the volume, the poses.
fn print_setup(input: &Input, picked: usize, params: &ReconstructionParams, gpu: &Gpu, poses: Poses, no_ground_truth: bool) {
    let (k, tsdf, depth, icp) = (input.intrinsics(), &params.tsdf, &params.depth, &params.icp);
    say!("sequence: {} ({} frames, using {picked}; {}x{}, fx {:.1} fy {:.1} cx {:.1} cy {:.1})", input.root().display(), input.len(), k.width, k.height, k.fx, k.fy, k.cx, k.cy);
    if let Some(camera) = input.stereo_camera() {
        say!(
            "stereo: baseline {} m, doffs {} px; fused: disparity up to {:.1} px, depth {}-{} m, occlusion mask {}, confidence mask {}, left-right check {}, weights: occlusion {}, confidence {}, view angle {}",
            camera.baseline,
            camera.doffs,
            depth.max_disparity,
            tsdf.depth_min,
            tsdf.depth_max,
            depth.occlusion_mask.map_or("off".to_string(), |t| format!("> {t}")),
            depth.confidence_mask.map_or("off".to_string(), |t| format!("< {t}")),
            depth.lr_check.map_or("off".to_string(), |t| format!("> {t} px")),
            if depth.occlusion_weight { "on" } else { "off" },
            if depth.confidence_weight { "on" } else { "off" },
            if depth.angle_weight { "on" } else { "off" }
        );
    }
    say!("adapter: {}", gpu.describe());
    say!(
        "volume: voxel {} mm, truncation {} mm, weight cap {}, budget {} blocks; {}",
        tsdf.voxel_size * 1e3,
        tsdf.truncation * 1e3,
        tsdf.weight_cap,
        tsdf.block_budget,
        match poses {
            Poses::Track => format!(
                "tracking: ICP gates {:.0} mm (x2 a coarser level) / {} degrees, {}",
                icp.distance_gate * 1e3,
                icp.angle_gate_deg,
                if no_ground_truth { "the first frame defines the world" } else { "starting from the first frame's pose" }
            ),
            Poses::Given => "fused at the given poses".to_string(),
        }
    );
}

/// Writes the preview, the mesh and the trajectory, prints the figures and writes them as JSON.
fn write_results(args: &Args, input: &Input, picked: &[usize], rec: &Reconstruction, gt: &[StampedPose], secs: f64, resumed: usize, memory: &MemoryTrace) -> CliResult<()> {
    let frames = rec.frames();
    let run_frames = frames.len() - resumed;
    let fused = frames.iter().filter(|f| f.fused()).count();
    let skipped = frames.len() - fused;
    let preview = args.out.join("preview.png");
    // at the frames' resolution (the model maps tracking uses may be coarser)
    let last = rec.pose().ok_or_else(|| CliError::failure("no frame was fused"))?;
    let maps = rec.raycast(rec.intrinsics(), &last)?;
    ensure_out_dir(&args.out)?;
    write_preview_png(&preview, &maps, PreviewMode::Shaded).map_err(CliError::output)?;
    let t = Instant::now();
    let mesh = rec.mesh(&MeshParams { min_weight: args.volume.min_weight })?;
    let mesh_ms = t.elapsed().as_secs_f64() * 1e3;
    let mesh_path = args.out.join("mesh.ply");
    io::ply::write_mesh_ply(&mesh_path, &mesh, PlyFormat::BinaryLittleEndian).map_err(CliError::output)?;
    let trajectory = rec.trajectory();
    let traj_path = args.out.join("trajectory.txt");
    write_tum(&traj_path, &trajectory).map_err(CliError::output)?;
    let ate = rec.trajectory_error(gt, args.max_dt)?;
    let tracking = !args.use_poses;
    let (tsdf, icp, depth) = (rec.params().tsdf, rec.params().icp, rec.params().depth);
    let k = input.intrinsics();

    let med = |f: fn(&StageMs) -> f64| stage_median(frames, f);
    say!();
    say!("{} frames: {fused} fused, {skipped} skipped (not tracked), in {secs:.2} s ({:.3} frames/s{})", frames.len(), run_frames as f64 / secs, if resumed > 0 { format!(" over the {run_frames} after the checkpoint") } else { String::new() });
    say!("  load a pair / frame        {:>10.2} ms median", med(|s| s.load));
    if input.stereo_camera().is_some() {
        say!("  network                    {:>10.2} ms", med(|s| s.network));
    }
    say!("  depth and weights          {:>10.2} ms", med(|s| s.depth));
    if tracking {
        say!("  tracking (ICP)             {:>10.2} ms", med(|s| s.tracking));
    }
    say!("  integration                {:>10.2} ms", med(|s| s.integrate));
    say!("  raycast                    {:>10.2} ms", med(|s| s.raycast));
    say!("  mesh (read back + marching cubes) {:.0} ms", mesh_ms);
    if let Some(a) = &ate {
        say!("trajectory error (ATE, {} poses): RMSE {:.2} cm, max {:.2} cm", a.pairs, a.rmse * 100.0, a.max * 100.0);
    }
    let stats = rec.volume().stats();
    say!("volume: {} of {} blocks, device memory {} (reconstruction {})", stats.blocks, stats.block_budget, mib(stats.total_bytes()), mib(rec.device_bytes()));
    if let Some(line) = memory.line() {
        say!("{line}");
    }
    say!("mesh: {} vertices, {} triangles", mesh.vertex_count(), mesh.triangle_count());
    say!("wrote {}, {}, {}", mesh_path.display(), traj_path.display(), preview.display());
    if let Some(path) = &args.json {
        let skipped_list: Vec<serde_json::Value> = frames
            .iter()
            .filter_map(|f| f.failure().map(|e| json!({"frame": picked[f.index], "timestamp": f.timestamp, "reason": e.to_string()})))
            .collect();
        let j = json!({
            "sequence": input.root().display().to_string(),
            "kind": if args.rgbd { "rgbd" } else { "stereo" },
            "frames": frames.len(),
            "fused": fused,
            "skipped": skipped_list,
            "tracking": tracking,
            "width": k.width,
            "height": k.height,
            "device": rec.gpu().describe(),
            "params": {
                "voxel_size_m": tsdf.voxel_size,
                "truncation_m": tsdf.truncation,
                "depth_min_m": tsdf.depth_min,
                "depth_max_m": tsdf.depth_max,
                "weight_cap": tsdf.weight_cap,
                "block_budget": tsdf.block_budget,
                "icp_distance_gate_m": icp.distance_gate,
                "icp_angle_gate_deg": icp.angle_gate_deg,
                "icp_photometric_weight": icp.photometric_weight,
                "max_disparity_px": depth.max_disparity,
                "occlusion_mask": depth.occlusion_mask,
                "occlusion_weight": depth.occlusion_weight,
                "confidence_mask": depth.confidence_mask,
                "confidence_weight": depth.confidence_weight,
                "lr_check_px": depth.lr_check,
                "angle_weight": depth.angle_weight,
            },
            "ms_per_frame": {
                "load": med(|s| s.load),
                "network": med(|s| s.network),
                "depth": med(|s| s.depth),
                "tracking": med(|s| s.tracking),
                "integrate": med(|s| s.integrate),
                "raycast": med(|s| s.raycast),
            },
            "frames_per_s": run_frames as f64 / secs,
            "resumed_after": resumed,
            "mesh_ms": mesh_ms,
            "ate": ate,
            "mesh": {"path": mesh_path.display().to_string(), "vertices": mesh.vertex_count(), "triangles": mesh.triangle_count()},
            "trajectory": traj_path.display().to_string(),
            "memory": {"device_bytes": rec.device_bytes(), "blocks": stats.blocks, "live_texture_bytes": drnet_wgpu::gpu::tensor::live_texture_bytes(), "host_rss": memory.json()},
        });
        let text = serde_json::to_string_pretty(&j).map_err(|e| CliError::failure(e.to_string()))?;
        io::write_bytes_atomic(path, text.as_bytes()).map_err(CliError::output)?;
        say!("wrote {}", path.display());
    }
    Ok(())
}
