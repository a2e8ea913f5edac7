//! Writes a synthetic stereo video with exact ground truth, the folder `drnet-wgpu reconstruct`
//! reads: the furnished room (`--scene room`, default; `--seed N` another room, drawn) seen along a handheld arc around its
//! table, or the table-top scene (`--scene table`) along its orbit; rectified pairs in `left/`
//! and `right/`, `camera.txt` with the baseline, `poses.txt`, and per frame the exact depth,
//! disparity, occlusion and normals under `gt/`, the scene's mesh `gt_mesh.ply` and
//! `synthetic.json` (the disparity range over the video among its figures).
//!
//! `cargo run --release --example synth_stereo -- OUT [--frames 40] [--width 320 --height 240] [--baseline 0.2] [--sweep 40]`
//!
//! The baseline and the path set the disparities: `d = fx B / z`. The default weights have
//! maxdisp 96 and do best under about 64 px; at 320x240 (fx 262.5) a 0.2 m baseline puts the
//! room's nearest surfaces (about 1 m) near 52 px and its walls (4 m) at 13 px.

use clap::Parser;
use drnet_synthetic::{default_intrinsics, random_room, table_orbit, table_scene, write_stereo_sequence, StereoRender};
use drnet_wgpu::fusion::trajectory::StampedPose;

#[derive(Parser)]
#[command(about = "Write a synthetic stereo video with exact ground truth")]
struct Args {
    /// Output folder (created)
    out: std::path::PathBuf,
    /// room or table
    #[arg(long, default_value = "room")]
    scene: String,
    /// The room drawn from this seed (0: the bundled room; drnet_synthetic::random_room)
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 40)]
    frames: usize,
    #[arg(long, default_value_t = 320)]
    width: u32,
    #[arg(long, default_value_t = 240)]
    height: u32,
    /// Stereo baseline, metres
    #[arg(long, default_value_t = 0.2)]
    baseline: f64,
    /// Degrees of the arc around the room's table (room scene)
    #[arg(long, default_value_t = 40.0)]
    sweep: f64,
    /// Frames per second of the timestamps
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Colour samples per pixel side
    #[arg(long, default_value_t = 2)]
    supersample: u32,
    /// Image noise, standard deviation in 8-bit levels
    #[arg(long, default_value_t = 1.5)]
    noise: f64,
    /// Largest distance between the GT mesh and the true surface, metres
    #[arg(long, default_value_t = 2e-4)]
    tolerance: f64,
}

fn main() {
    let a = Args::parse();
    let run = || -> drnet_wgpu::Result<()> {
        let k = default_intrinsics(a.width, a.height);
        let (scene, poses): (_, Vec<StampedPose>) = match a.scene.as_str() {
            "room" => {
                let (scene, path) = random_room(a.seed, a.sweep.to_radians());
                (scene, path.poses(a.frames, a.fps, 0.0)?)
            }
            "table" => (table_scene(), table_orbit().poses(a.frames, a.fps, 0.0)?),
            s => return Err(drnet_wgpu::Error::InvalidArgument(format!("--scene {s}: room or table"))),
        };
        let opts = StereoRender { supersample: a.supersample, noise: a.noise / 255.0, ..Default::default() };
        let t = std::time::Instant::now();
        let info = write_stereo_sequence(&a.out, &scene, &k, a.baseline, &poses, &opts, a.tolerance, |i, n| {
            if i % 10 == 0 || i == n {
                eprint!("\rframe {i}/{n}");
            }
        })?;
        eprintln!();
        println!(
            "{}: {} frames {}x{} in {:.1} s; baseline {} m; depth {:.2}-{:.2} m (1-99 %: {:.2}-{:.2}); disparity {:.1}-{:.1} px (1-99 %: {:.1}-{:.1}); {:.1} % occluded; GT mesh {} triangles within {:.1e} m",
            a.out.display(),
            info.frames,
            info.width,
            info.height,
            t.elapsed().as_secs_f64(),
            info.baseline_m,
            info.depth_m[0],
            info.depth_m[1],
            info.depth_m[2],
            info.depth_m[3],
            info.disparity_px[0],
            info.disparity_px[1],
            info.disparity_px[2],
            info.disparity_px[3],
            100.0 * info.occluded_fraction,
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
