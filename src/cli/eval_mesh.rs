//! `drnet-wgpu eval-mesh`: a reconstructed mesh (or point cloud) scored against a ground-truth
//! mesh: point-to-plane RMSE (the paper's), accuracy, completeness, precision / recall /
//! F-score at tau (Tanks and Temples), each printed with its threshold.

use std::path::PathBuf;

use drnet_wgpu::fusion::metrics::{evaluate, MetricOptions};
use drnet_wgpu::io;

use super::{check_out_file, CliError, CliResult};

const ABOUT: &str = "Score a reconstructed PLY mesh against a ground-truth PLY mesh: RMSE, accuracy, completeness, F-score";

const LONG_ABOUT: &str = "\
Scores RECON against GT, both PLY files (binary or ASCII; a file without faces is scored as a
point cloud). Point-to-plane RMSE: for each reconstruction vertex, the distance to the
ground-truth surface along its normal at the nearest point (the paper's metric). Accuracy
and completeness: mean distance from points sampled uniformly by area on the reconstruction
to the ground truth, and from the ground truth to the reconstruction. Precision, recall and
F-score: the share of those samples within tau. Distances are exact point-triangle distances;
the sampling is seeded, so figures repeat. All distances in metres.";

const EXAMPLES: &str = "\
Examples:
  drnet-wgpu eval-mesh fused.ply seq/gt_mesh.ply
  drnet-wgpu eval-mesh fused.ply seq/gt_mesh.ply --tau 0.01 --json metrics.json";

#[derive(clap::Args, Debug)]
#[command(about = ABOUT, long_about = LONG_ABOUT, after_help = EXAMPLES)]
pub struct Args {
    /// The reconstruction (PLY mesh or point cloud)
    pub recon: PathBuf,
    /// The ground truth (PLY mesh)
    pub gt: PathBuf,
    /// Threshold of precision / recall / F-score, metres
    #[arg(long, value_name = "M", default_value_t = 0.005)]
    pub tau: f64,
    /// Surface samples per tau^2 of area (accuracy, completeness, F-score)
    #[arg(long, value_name = "N", default_value_t = 4.0)]
    pub samples_per_tau2: f64,
    /// Seed of the surface sampling
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Threads (0: all)
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Also write the figures as JSON
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

pub fn run(args: Args) -> CliResult<()> {
    if !(args.tau.is_finite() && args.tau > 0.0) {
        return Err(CliError::usage(format!("--tau {}: need a positive distance in metres", args.tau)));
    }
    if !(args.samples_per_tau2.is_finite() && args.samples_per_tau2 > 0.0) {
        return Err(CliError::usage(format!("--samples-per-tau2 {}: need a positive number", args.samples_per_tau2)));
    }
    if let Some(j) = &args.json {
        check_out_file(j, "--json file")?;
    }
    let opts = MetricOptions { tau: args.tau, samples_per_tau2: args.samples_per_tau2, seed: args.seed, threads: args.threads, ..Default::default() };
    let m = evaluate(&args.recon, &args.gt, &opts)?;
    say!("{} against {}", args.recon.display(), args.gt.display());
    say!("{m}");
    if let Some(path) = &args.json {
        let mut j = serde_json::to_value(&m).map_err(|e| CliError::failure(e.to_string()))?;
        j["recon"] = args.recon.display().to_string().into();
        j["gt"] = args.gt.display().to_string().into();
        let text = serde_json::to_string_pretty(&j).map_err(|e| CliError::failure(e.to_string()))?;
        io::write_bytes_atomic(path, text.as_bytes()).map_err(CliError::output)?;
        say!("wrote {}", path.display());
    }
    Ok(())
}
