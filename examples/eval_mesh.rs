//! Scores a reconstructed mesh (or point cloud) against a ground-truth mesh, until the
//! command line's `eval-mesh` exists: point-to-plane RMSE, accuracy, completeness and
//! precision / recall / F-score at tau (see `drnet_wgpu::fusion::metrics`).
//!
//! `cargo run --release --example eval_mesh -- RECON.ply GT.ply [--tau 0.005] [--json]`

use clap::Parser;
use drnet_wgpu::fusion::metrics::{evaluate, MetricOptions};

#[derive(Parser)]
#[command(about = "Score a reconstructed PLY mesh against a ground-truth PLY mesh")]
struct Args {
    recon: std::path::PathBuf,
    gt: std::path::PathBuf,
    /// Threshold of precision / recall / F-score, metres
    #[arg(long, default_value_t = 0.005)]
    tau: f64,
    /// Samples per tau^2 of surface
    #[arg(long, default_value_t = 4.0)]
    samples_per_tau2: f64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Threads (0: all)
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

fn main() {
    let a = Args::parse();
    let opts = MetricOptions { tau: a.tau, samples_per_tau2: a.samples_per_tau2, seed: a.seed, threads: a.threads, ..Default::default() };
    match evaluate(&a.recon, &a.gt, &opts) {
        Ok(m) if a.json => println!("{}", serde_json::to_string_pretty(&m).unwrap_or_default()),
        Ok(m) => println!("{} against {}\n{m}", a.recon.display(), a.gt.display()),
        Err(e) => {
            eprintln!("error: {e}");
            let usage = matches!(e, drnet_wgpu::Error::InvalidArgument(_) | drnet_wgpu::Error::Dataset { .. } | drnet_wgpu::Error::Io { .. });
            std::process::exit(if usage { 2 } else { 1 });
        }
    }
}
