//! `drnet-wgpu fuse`: a TUM-layout RGB-D folder with known poses fused into a TSDF volume on
//! the GPU, meshed, written as PLY; ms per stage, frames per second and memory.

use std::path::PathBuf;
use std::time::Instant;

use drnet_wgpu::fusion::rgbd::{RgbdOptions, RgbdSequence};
use drnet_wgpu::fusion::trajectory::{write_tum, StampedPose, DEFAULT_MAX_DT};
use drnet_wgpu::fusion::frame::write_preview_png;
use drnet_wgpu::fusion::volume::{VolumeExtra, VolumeFile};
use drnet_wgpu::fusion::{DepthFrame, MeshParams, PreviewMode, RaycastView, Volume};
use drnet_wgpu::io::{self, PlyFormat};
use serde_json::json;


use super::{check_out_file, ensure_out_dir, mib, note, prepare_out_dir, progress_bar, CliError, CliResult, MemoryTrace};

const ABOUT: &str = "Fuse an RGB-D sequence with known poses into a TSDF volume on the GPU and write its mesh (PLY)";

const LONG_ABOUT: &str = "\
Fuses a TUM RGB-D folder (rgb.txt, depth.txt, 16-bit depth PNGs, groundtruth.txt or --poses,
camera.txt with fx fy cx cy width height [depth_scale] [baseline]) into a sparse TSDF volume
on the GPU: 8^3-voxel blocks found through a GPU hash table, allocated for each frame's
truncation band, projective integration with a running weighted average (weight capped), colour
averaged with the same weights. Then the volume is raycast from the last pose (a shaded preview)
and meshed by marching cubes (shared vertices, TSDF-gradient normals, colours).

Writes OUT/mesh.ply (binary; x y z nx ny nz red green blue, triangle faces), OUT/preview.png,
OUT/trajectory.txt (the poses fused, TUM format), with --points OUT/points.ply (the mesh's
vertices as a point cloud) and with --json FILE the run's figures. The block budget bounds the
memory (printed before any work); when a frame needs more blocks than remain, its new blocks
are not fused and a warning says how many.";

const EXAMPLES: &str = "\
Examples:
  cargo run --release --example synth_rgbd -- seq        (a synthetic 640x480 sequence with its ground truth)
  drnet-wgpu fuse seq --voxel 0.004 --out fused
  drnet-wgpu eval-mesh fused/mesh.ply seq/gt_mesh.ply
  drnet-wgpu fuse rgbd_dataset_freiburg1_xyz --voxel 0.01 --truncation 0.04 --depth-max 3 --json fuse.json";

#[derive(clap::Args, Debug)]
#[command(about = ABOUT, long_about = LONG_ABOUT, after_help = EXAMPLES)]
pub struct Args {
    /// The sequence folder (TUM RGB-D layout)
    pub sequence: PathBuf,
    /// Output folder (created if needed)
    #[arg(long, short, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    #[command(flatten)]
    pub volume: super::VolumeArgs,
    /// Camera file [default: SEQUENCE/camera.txt]
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// TUM trajectory (camera-to-world) instead of SEQUENCE/groundtruth.txt
    #[arg(long, value_name = "FILE")]
    pub poses: Option<PathBuf>,
    /// Depth PNG units per metre, instead of the camera file's (TUM: 5000)
    #[arg(long, value_name = "S")]
    pub depth_scale: Option<f64>,
    /// Largest timestamp difference when associating depth, colour and poses (seconds)
    #[arg(long, value_name = "S", default_value_t = DEFAULT_MAX_DT)]
    pub max_dt: f64,
    #[command(flatten)]
    pub frames: super::FrameArgs,
    /// Ignore the colour images (grey mesh)
    #[arg(long)]
    pub no_color: bool,
    /// Also write the mesh's vertices as a point cloud (points.ply)
    #[arg(long)]
    pub points: bool,
    /// Write the run's figures as JSON
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Continue integrating into a volume file `--save` wrote (its voxel size, truncation and
    /// weight cap; its trajectory continues)
    #[arg(long, value_name = "VOL")]
    pub load: Option<PathBuf>,
    /// Write the volume and the trajectory fused into it to a volume file (safetensors) at the end
    #[arg(long, value_name = "VOL")]
    pub save: Option<PathBuf>,
    #[command(flatten)]
    pub checkpoints: super::CheckpointArgs,
    #[command(flatten)]
    pub device: super::DeviceArgs,
}

/// Median of the figures, 0 when there are none.
fn median_ms(v: &[f64]) -> f64 {
    super::median(v)
}

/// What a checkpoint of a fuse run holds besides the volume and the trajectory: the run it is
/// of (checked on resume), the frames done and the budget warnings so far.
fn run_description(args: &Args, seq: &RgbdSequence, picked: &[usize]) -> String {
    let root = std::fs::canonicalize(&seq.root).unwrap_or_else(|_| seq.root.clone());
    format!(
        "fuse {}; {}; camera {:?}, poses {:?}, depth scale {:?}, max dt {}, colour {}, loaded {:?}",
        root.display(),
        args.frames.describe(picked),
        args.camera,
        args.poses,
        args.depth_scale,
        args.max_dt,
        !args.no_color,
        args.load
    )
}

pub fn run(args: Args) -> CliResult<()> {
    args.frames.check()?;
    args.checkpoints.check()?;
    if let Some(j) = &args.json {
        check_out_file(j, "--json file")?;
    }
    if let Some(f) = &args.save {
        check_out_file(f, "--save file")?;
    }
    let opts = RgbdOptions {
        camera: args.camera.clone(),
        poses: args.poses.clone(),
        depth_scale: args.depth_scale,
        max_dt: args.max_dt,
        require_poses: true,
    };
    let seq = RgbdSequence::open(&args.sequence, &opts)?;
    let picked = args.frames.pick(seq.len());
    if picked.is_empty() {
        return Err(CliError::usage(format!("{}: no frames to fuse", args.sequence.display())));
    }
    let k = seq.camera.intrinsics;
    prepare_out_dir(&args.out)?;
    let run_text = run_description(&args, &seq, &picked);
    // where the volume starts: a checkpoint of this run, a volume file, or empty
    let ckpt_path = args.checkpoints.path(&args.out);
    let resumed = match args.checkpoints.to_resume(&args.out) {
        Some(p) => {
            let file = VolumeFile::read(&p)?;
            if file.extra.text.get("run") != Some(&run_text) {
                return Err(CliError::usage(format!(
                    "{}: a checkpoint of another run ({}); this run is {run_text}: remove it, or run without --resume",
                    p.display(),
                    file.extra.text.get("run").map_or("not a fuse checkpoint", String::as_str)
                )));
            }
            Some(file)
        }
        None => None,
    };
    let loaded = match (&resumed, &args.load) {
        (None, Some(p)) => Some(VolumeFile::read(p)?),
        _ => None,
    };
    let params = match resumed.as_ref().or(loaded.as_ref()) {
        Some(f) => args.volume.params_for(&f.params, &format!("the volume of {}", args.load.as_ref().map_or(ckpt_path.display(), |p| p.display())))?,
        None => args.volume.params()?,
    };
    if let Some(f) = resumed.as_ref().or(loaded.as_ref()) {
        if f.blocks.len() > params.block_budget as usize {
            return Err(CliError::usage(format!("--blocks {}: the volume holds {} blocks; give at least that", params.block_budget, f.blocks.len())));
        }
    }
    let gpu = args.device.open()?;
    let need = Volume::memory_for(params.block_budget, gpu.limits.max_texture_dimension_3d)?;
    say!("sequence: {} ({} frames, fusing {}; {}x{}, fx {:.1} fy {:.1} cx {:.1} cy {:.1})", seq.root.display(), seq.len(), picked.len(), k.width, k.height, k.fx, k.fy, k.cx, k.cy);
    say!("adapter: {}", gpu.describe());
    say!(
        "volume: voxel {} mm, truncation {} mm, depth {}-{} m, weight cap {}, budget {} blocks ({} of voxels and tables)",
        params.voxel_size * 1e3,
        params.truncation * 1e3,
        params.depth_min,
        params.depth_max,
        params.weight_cap,
        params.block_budget,
        mib(need)
    );
    let (mut volume, mut fused, done, mut refused, mut warned) = match resumed.as_ref().or(loaded.as_ref()) {
        Some(f) => {
            let volume = f.volume(gpu.clone(), Some(params.block_budget))?;
            let count = |k: &str| f.extra.text.get(k).and_then(|v| v.parse::<usize>().ok()).unwrap_or(0);
            let done = count("frames_done").min(picked.len());
            match &resumed {
                Some(_) => say!("resuming from {}: {done} of {} frames done, {} blocks", ckpt_path.display(), picked.len(), f.blocks.len()),
                None => say!("loaded {}: {} blocks, {} poses fused before", args.load.as_ref().expect("loaded").display(), f.blocks.len(), f.trajectory.len()),
            }
            let resumed = resumed.is_some();
            (volume, f.trajectory.clone(), if resumed { done } else { 0 }, if resumed { count("refused") } else { 0 }, if resumed { count("warned") } else { 0 })
        }
        None => (Volume::new(gpu.clone(), params)?, Vec::new(), 0, 0, 0),
    };
    drop((resumed, loaded));
    volume.set_profiling(true);

    let pb = progress_bar(picked.len() as u64, "fuse");
    pb.set_position(done as u64);
    let (mut load_ms, mut frame_ms, mut stage_ms) = (Vec::new(), Vec::new(), Vec::new());
    let mut memory = MemoryTrace::default();
    let start = Instant::now();
    let mut last_pose = fused.last().map(|s| s.pose);
    for (n, &i) in picked.iter().enumerate().skip(done) {
        let t = Instant::now();
        let f = seq.frame(i)?;
        load_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let pose = f.pose.ok_or_else(|| CliError::usage(format!("{}: frame {i} has no pose", args.sequence.display())))?;
        let color: Option<&[[f32; 3]]> = match (&f.color, args.no_color) {
            (Some(c), false) => Some(bytemuck::cast_slice(&c.data)),
            _ => None,
        };
        let frame = DepthFrame { depth: &f.depth.data, color, confidence: None };
        let t = Instant::now();
        let report = volume.integrate(&frame, &k, &pose)?;
        frame_ms.push(t.elapsed().as_secs_f64() * 1e3);
        if let Some(s) = report.stage_ms {
            stage_ms.push(s);
        }
        refused += report.refused;
        if let Some(w) = report.warning() {
            warned += 1;
            if warned <= 5 {
                note(&pb, &format!("warning: frame {i} (t = {:.3}): {w}", f.timestamp));
            }
        }
        fused.push(StampedPose { timestamp: f.timestamp, pose });
        last_pose = Some(pose);
        let secs = start.elapsed().as_secs_f64();
        pb.set_message(format!("fuse {:.1} frames/s, {} blocks", (n + 1 - done) as f64 / secs, report.blocks));
        pb.inc(1);
        memory.sample(n + 1 - done, picked.len() - done);
        if args.checkpoints.due(n + 1, picked.len()) {
            let mut extra = VolumeExtra::default();
            for (k, v) in [("run", run_text.clone()), ("frames_done", (n + 1).to_string()), ("refused", refused.to_string()), ("warned", warned.to_string())] {
                extra.text.insert(k.to_string(), v);
            }
            ensure_out_dir(ckpt_path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new(".")))?;
            VolumeFile { params, blocks: volume.read_blocks()?, trajectory: fused.clone(), extra }.write(&ckpt_path).map_err(CliError::output)?;
        }
    }
    pb.finish_and_clear();
    let fuse_secs = start.elapsed().as_secs_f64();
    if warned > 5 {
        say!("warning: {warned} frames were not fused whole ({refused} blocks refused in all; see the first 5 above)");
    }

    // a raycast from the last pose: the preview; then the raycast's time, the median of three
    // more into the same maps (the first also creates its pipeline and the maps are read back)
    let last_pose = last_pose.ok_or_else(|| CliError::failure("no frame was fused"))?;
    let t = Instant::now();
    let mut view = RaycastView::new(gpu.clone(), &k)?;
    volume.raycast_into(&mut view, &last_pose)?;
    let maps = view.read()?;
    let first_raycast_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut times = Vec::new();
    for _ in 0..3 {
        let t = Instant::now();
        volume.raycast_into(&mut view, &last_pose)?;
        gpu.wait()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let raycast_ms = median_ms(&times);
    ensure_out_dir(&args.out)?;
    let preview = args.out.join("preview.png");
    write_preview_png(&preview, &maps, PreviewMode::Shaded).map_err(CliError::output)?;

    let (mesh, [read_s, mesh_s]) = volume.extract_mesh_timed(&MeshParams { min_weight: args.volume.min_weight })?;
    let mesh_path = args.out.join("mesh.ply");
    io::ply::write_mesh_ply(&mesh_path, &mesh, PlyFormat::BinaryLittleEndian).map_err(CliError::output)?;
    if args.points {
        let comment = "vertices of the fused mesh (drnet-wgpu fuse)";
        io::ply::write_points_ply(args.out.join("points.ply"), &mesh.positions, &mesh.normals, &mesh.colors, PlyFormat::BinaryLittleEndian, comment)
            .map_err(CliError::output)?;
    }
    let traj = args.out.join("trajectory.txt");
    write_tum(&traj, &fused).map_err(CliError::output)?;
    if let Some(path) = &args.save {
        volume.save(path, &fused).map_err(CliError::output)?;
        say!("saved the volume ({} blocks, {} poses) to {}", volume.block_count(), fused.len(), path.display());
    }

    let stats = volume.stats();
    let frames = picked.len() - done;
    let fps = frames as f64 / fuse_secs;
    let med = |k: usize| median_ms(&stage_ms.iter().map(|s| s[k]).collect::<Vec<_>>());
    say!();
    say!("fused {frames} frames in {fuse_secs:.2} s ({fps:.2} frames/s)");
    say!("  load a frame (PNG decode)      {:>9.2} ms median", median_ms(&load_ms));
    say!("  integrate (upload + GPU + wait){:>9.2} ms median per frame", median_ms(&frame_ms));
    if !stage_ms.is_empty() {
        say!("    on the device: touch {:.2} + allocate {:.2} + integrate {:.2} ms (median, GPU timestamps)", med(0), med(1), med(2));
    }
    say!("  raycast one {}x{} view       {:>9.2} ms median of 3 (the first, with its pipeline and the maps read back: {first_raycast_ms:.0} ms)", k.width, k.height, raycast_ms);
    say!("  mesh: read back {:.0} ms + marching cubes {:.0} ms", read_s * 1e3, mesh_s * 1e3);
    say!(
        "volume: {} of {} blocks ({:.1} %), device memory {} (voxels {} + tables {} + frame {})",
        stats.blocks,
        stats.block_budget,
        100.0 * stats.blocks as f64 / stats.block_budget.max(1) as f64,
        mib(stats.total_bytes()),
        mib(stats.voxel_bytes),
        mib(stats.table_bytes),
        mib(stats.frame_bytes)
    );
    if let Some(line) = memory.line() {
        say!("{line}");
    }
    say!("mesh: {} vertices, {} triangles", mesh.vertex_count(), mesh.triangle_count());
    say!("wrote {}, {}, {}", mesh_path.display(), preview.display(), traj.display());
    if let Some(path) = &args.json {
        let stage = |k: usize| if stage_ms.is_empty() { serde_json::Value::Null } else { med(k).into() };
        let j = json!({
            "sequence": seq.root.display().to_string(),
            "frames": frames,
            "frames_in_sequence": seq.len(),
            "frames_not_fused_whole": warned,
            "width": k.width,
            "height": k.height,
            "device": gpu.describe(),
            "backend": format!("{:?}", gpu.info.backend),
            "params": {
                "voxel_size_m": params.voxel_size,
                "truncation_m": params.truncation,
                "depth_min_m": params.depth_min,
                "depth_max_m": params.depth_max,
                "weight_cap": params.weight_cap,
                "block_budget": params.block_budget,
                "min_weight": args.volume.min_weight,
            },
            "ms_per_frame": {
                "load": median_ms(&load_ms),
                "integrate": median_ms(&frame_ms),
                "device_touch": stage(0),
                "device_allocate": stage(1),
                "device_integrate": stage(2),
                "raycast": raycast_ms,
                "raycast_first_with_readback": first_raycast_ms,
            },
            "mesh_ms": (read_s + mesh_s) * 1e3,
            "mesh_readback_ms": read_s * 1e3,
            "mesh_marching_cubes_ms": mesh_s * 1e3,
            "frames_per_s": fps,
            "blocks": {"allocated": stats.blocks, "budget": stats.block_budget, "not_allocated": refused},
            "memory": {"volume_bytes": stats.voxel_bytes + stats.table_bytes, "device_peak_bytes": stats.total_bytes(), "live_texture_bytes": drnet_wgpu::gpu::tensor::live_texture_bytes(), "host_rss": memory.json()},
            "mesh": {"path": mesh_path.display().to_string(), "vertices": mesh.vertex_count(), "triangles": mesh.triangle_count()},
        });
        let text = serde_json::to_string_pretty(&j).map_err(|e| CliError::failure(e.to_string()))?;
        io::write_bytes_atomic(path, text.as_bytes()).map_err(CliError::output)?;
        say!("wrote {}", path.display());
    }
    Ok(())
}
