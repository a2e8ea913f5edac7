//! Writes a synthetic RGB-D sequence with exact ground truth in the TUM RGB-D layout: the
//! default table-top scene (a box, a cube, a cylinder and two spheres on a table) seen along
//! one orbit at 0.6-1.5 m, `rgb/`, `depth/` (16-bit, 5000 per metre), `rgb.txt`,
//! `depth.txt`, `groundtruth.txt`, `camera.txt`, `gt_mesh.ply` and `synthetic.json`.
//!
//! `cargo run --release --example synth_rgbd -- OUT [--frames 120] [--width 640 --height 480]
//! [--scene table|room] [--sweep 40]` (`room`: the furnished room along a handheld arc, as
//! `synth_stereo` writes it; the long runs of `docs/fusion.md` use it)
//!
//! The 640x480 sequence is the benchmark one (`benches/fusion_open3d.py` reads it).

use clap::Parser;
use drnet_synthetic::{default_intrinsics, room_path, room_scene, table_orbit, table_scene, write_sequence};
use drnet_wgpu::fusion::trajectory::StampedPose;

#[derive(Parser)]
#[command(about = "Write a synthetic TUM RGB-D sequence with its ground-truth mesh")]
struct Args {
    /// Output folder (created)
    out: std::path::PathBuf,
    /// table or room
    #[arg(long, default_value = "table")]
    scene: String,
    /// Degrees of the arc around the room's table (room scene)
    #[arg(long, default_value_t = 40.0)]
    sweep: f64,
    #[arg(long, default_value_t = 120)]
    frames: usize,
    #[arg(long, default_value_t = 640)]
    width: u32,
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// Frames per second of the timestamps
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Depth PNG units per metre
    #[arg(long, default_value_t = 5000.0)]
    depth_scale: f64,
    /// Largest distance between the GT mesh and the true surface, metres
    #[arg(long, default_value_t = 5e-5)]
    tolerance: f64,
}

fn main() {
    let a = Args::parse();
    let run = || -> drnet_wgpu::Result<()> {
        let k = default_intrinsics(a.width, a.height);
        let (scene, poses): (_, Vec<StampedPose>) = match a.scene.as_str() {
            "table" => (table_scene(), table_orbit().poses(a.frames, a.fps, 1000.0)?),
            "room" => (room_scene(), room_path(a.sweep.to_radians()).poses(a.frames, a.fps, 1000.0)?),
            s => return Err(drnet_wgpu::Error::InvalidArgument(format!("--scene {s}: table or room"))),
        };
        let t = std::time::Instant::now();
        let info = write_sequence(&a.out, &scene, &k, &poses, a.depth_scale, a.tolerance, |i, n| {
            if i % 10 == 0 || i == n {
                eprint!("\rframe {i}/{n}");
            }
        })?;
        eprintln!();
        println!(
            "{}: {} frames {}x{} in {:.1} s; depth {:.3}-{:.3} m, {:.1} % of pixels valid; GT mesh {} triangles within {:.2e} m of the surface",
            a.out.display(),
            info.frames,
            info.width,
            info.height,
            t.elapsed().as_secs_f64(),
            info.depth_min_m,
            info.depth_max_m,
            100.0 * info.valid_fraction,
            info.gt_triangles,
            info.gt_error_bound_m
        );
        Ok(())
    };
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(if matches!(e, drnet_wgpu::Error::InvalidArgument(_)) { 2 } else { 1 });
    }
}
