//! `drnet-wgpu`: StereoDRNet stereo depth and fusion on the command line (infer, bench, eval,
//! fuse, reconstruct, eval-mesh, info).

mod cli;

use clap::{Parser, Subcommand};

const EXAMPLES: &str = "\
Examples:
  drnet-wgpu infer left.png right.png --out out --focal 721.5 --baseline 0.54
  drnet-wgpu bench --width 960 --height 540
  drnet-wgpu eval datasets/kitti2015 --layout kitti2015 --json kitti.json
  drnet-wgpu fuse rgbd_sequence --voxel 0.01 --out fused
  drnet-wgpu reconstruct stereo_video --voxel 0.02 --out recon
  drnet-wgpu eval-mesh fused/mesh.ply gt_mesh.ply
  drnet-wgpu info

The adapter is chosen with --adapter or the DRNET_ADAPTER environment variable (auto, cpu,
vulkan, metal, dx12, gl, or part of an adapter's name). Without a GPU it runs on the project's
Mesa 25 lavapipe where scripts/setup.sh unpacked it (target/mesa/25), else on the installed
driver; DRNET_MESA=system chooses the installed one. RUST_LOG=info shows more logging.
Exit codes: 0 success, 2 bad usage or input, 1 any other failure.";

#[derive(Parser, Debug)]
#[command(name = "drnet-wgpu", version, about = "StereoDRNet stereo depth and TSDF fusion on any GPU (wgpu, hand-written WGSL)",
          after_help = EXAMPLES, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    Infer(cli::infer::Args),
    Bench(cli::bench::Args),
    Eval(cli::eval::Args),
    Fuse(cli::fuse::Args),
    Reconstruct(cli::reconstruct::Args),
    #[command(name = "eval-mesh")]
    EvalMesh(cli::eval_mesh::Args),
    Info(cli::info::Args),
}

/// Help and version go out as clap writes them; a usage error as one `error: ...` line (its
/// lines up to the first blank one, joined), exit code 2, like the subcommands' own errors.
fn usage_error(e: clap::Error) -> ! {
    use clap::error::ErrorKind;
    if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand) {
        e.exit();
    }
    let text = e.render().to_string();
    let line: Vec<&str> = text.lines().take_while(|l| !l.trim().is_empty()).map(str::trim).collect();
    eprintln!("{}", line.join(" "));
    std::process::exit(2);
}

fn main() {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("error")).init();
    let cli = Cli::try_parse().unwrap_or_else(|e| usage_error(e));
    let result = match cli.command {
        Command::Infer(a) => cli::infer::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Fuse(a) => cli::fuse::run(a),
        Command::Reconstruct(a) => cli::reconstruct::run(a),
        Command::EvalMesh(a) => cli::eval_mesh::run(a),
        Command::Info(a) => cli::info::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {}", e.message);
        std::process::exit(e.code);
    }
}
