//! The command line's shared parts: errors and exit codes, the weight file lookup, the
//! device, output folders, image pairs and progress bars. One module per subcommand.

/// `println!` that ignores a closed stdout (`drnet-wgpu info | head`) instead of panicking.
macro_rules! say {
    () => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout());
    }};
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

pub mod bench;
pub mod eval;
pub mod eval_mesh;
pub mod fuse;
pub mod info;
pub mod infer;
pub mod reconstruct;

use std::fs::OpenOptions;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use drnet_wgpu::error::Error;
use drnet_wgpu::gpu::driver;
use drnet_wgpu::fusion::TsdfParams;
use drnet_wgpu::ops::conv::Winograd;
use drnet_wgpu::ops::median::MedianFilter;
use drnet_wgpu::{io, AdapterChoice, Engine, Gpu, GpuOptions, Regression, RgbImage};
use indicatif::{ProgressBar, ProgressStyle};

/// Exit code of a failure that is not the user's input (device, writing outputs).
pub const EXIT_FAILURE: i32 = 1;
/// Exit code of bad usage or bad input (arguments, missing or unreadable files).
pub const EXIT_USAGE: i32 = 2;

/// Help of the subcommands' `--mode-window PX`.
pub const MODE_WINDOW_HELP: &str = "Average the disparity only within PX of its most likely value (sub-pixel MAP; \
4 = one cost-volume plane either side) instead of over every disparity as the paper does: a pixel with \
two candidate depths gets one of them, not a value between";

/// Help of the subcommands' `--median PX`.
pub const MEDIAN_HELP: &str = "Pass the disparity through a joint weighted median filter of radius PX guided by the \
left image (10 is a good start; off by default): disparity that spills across an object's outline snaps back to it";

/// Help of the subcommands' `--subpixel`.
pub const SUBPIXEL_HELP: &str = "Refine the disparity to sub-pixel precision by block matching the two images around it \
(9x9 ZNCC, a parabola through three costs, at most 1 px; off by default; before --median when both are given)";

/// Help of the subcommands' `--scale`.
pub const SCALE_HELP: &str = "Run the network on the pair resized by S (0.25-4) and resize its outputs back, \
disparities in the input's pixels; or `auto`, the default of infer and eval: the network at 1 and, where the \
pair's disparities leave room, at 1.5, keeping the answer whose two views agree best (about 3.25x the time when 1.5 is kept, 2.95x when 1 is; the \
rule was derived on synthetic scenes: weights/README.md). Above 1 the network sees finer structure; S times the \
largest disparity must stay under the model's maxdisp, so S under 1 fits pairs with larger disparities. \
Costs about S^2 the time and memory. bench and reconstruct run at one scale: 1 unless given";

/// `--scale`: a number, or `auto` (see [`SCALE_HELP`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ScaleArg {
    Auto,
    Fixed(f32),
}

fn parse_scale(s: &str) -> Result<ScaleArg, String> {
    if s.eq_ignore_ascii_case("auto") {
        return Ok(ScaleArg::Auto);
    }
    s.parse::<f32>().map(ScaleArg::Fixed).map_err(|_| format!("'{s}' is neither a number nor 'auto'"))
}

/// The device flag every subcommand takes.
#[derive(clap::Args, Debug, Clone)]
pub struct DeviceArgs {
    /// Adapter: auto, cpu, vulkan, metal, dx12, gl or part of its name [default: $DRNET_ADAPTER or auto]
    #[arg(long, value_name = "NAME")]
    pub adapter: Option<String>,
}

impl DeviceArgs {
    /// Opens the device `--adapter` (else `DRNET_ADAPTER`, else auto) names and runs its
    /// self-check (every kernel once on tiny inputs against the CPU's answers; about 0.8-1.0 s on
    /// lavapipe once its shaders are compiled), so a driver that computes wrong results stops
    /// the command with an error instead of giving wrong depth.
    ///
    /// Where the project's lavapipe (`drnet_wgpu::gpu::driver`) was chosen by default and fails
    /// its self-check, the command says so and runs on the installed driver instead.
    pub fn open(&self) -> CliResult<Arc<Gpu>> {
        let opts = GpuOptions { adapter: adapter_choice(self.adapter.as_deref()), ..Default::default() };
        let gpu = Gpu::new(&opts)?;
        match gpu.self_check() {
            Err(e @ Error::SelfCheck { .. }) if gpu.on_project_driver() && std::env::var(driver::MESA_ENV).is_err() => {
                eprintln!("warning: {e}; running on the installed driver instead ({}=system chooses it from the start)", driver::MESA_ENV);
                let gpu = Gpu::new(&GpuOptions { skip_project_driver: true, ..opts })?;
                gpu.self_check()?;
                Ok(Arc::new(gpu))
            }
            r => {
                r?;
                Ok(Arc::new(gpu))
            }
        }
    }
}

/// The flags of the subcommands that run a trained model (`infer`, `eval`): the weight file,
/// the device and how the answer is made.
#[derive(clap::Args, Debug, Clone)]
pub struct EngineArgs {
    /// Weight file [default: weights/drnet-default.safetensors]
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    #[command(flatten)]
    pub device: DeviceArgs,
    #[command(flatten)]
    pub answer: AnswerArgs,
}

impl EngineArgs {
    /// The weight file, the device and the engine set up as the flags ask (`--scale` as
    /// `default_scale` when not given).
    pub fn load(&self, default_scale: ScaleArg) -> CliResult<(PathBuf, Arc<Gpu>, Engine)> {
        let weights = resolve_weights(self.weights.as_deref())?;
        let gpu = self.device.open()?;
        let engine = self.answer.apply(Engine::from_file(gpu.clone(), &weights)?, default_scale)?;
        Ok((weights, gpu, engine))
    }
}

/// How the answer is made from the network (`infer`, `eval` and `bench` take the same flags):
/// the scale, the regression and the optional post-processing.
#[derive(clap::Args, Debug, Clone)]
pub struct AnswerArgs {
    #[arg(long, value_name = "S|auto", value_parser = parse_scale, help = SCALE_HELP)]
    pub scale: Option<ScaleArg>,
    #[arg(long, value_name = "PX", help = MODE_WINDOW_HELP)]
    pub mode_window: Option<u32>,
    #[arg(long, help = SUBPIXEL_HELP)]
    pub subpixel: bool,
    #[arg(long, value_name = "PX", help = MEDIAN_HELP)]
    pub median: Option<u32>,
    #[arg(long, value_name = "SIZE", value_parser = parse_size, help = MAX_MEMORY_HELP)]
    pub max_memory: Option<u64>,
}

/// The TSDF volume's flags (`fuse` and `reconstruct` take the same). The values are options so
/// that a volume loaded from a file (`fuse --load`) keeps its own where a flag is not given.
#[derive(clap::Args, Debug, Clone)]
pub struct VolumeArgs {
    /// Voxel edge, metres [default: 0.01]
    #[arg(long, value_name = "M")]
    pub voxel: Option<f32>,
    /// Truncation distance mu, metres [default: 4 voxels]
    #[arg(long, value_name = "M")]
    pub truncation: Option<f32>,
    /// Depths under this (metres) are not fused [default: 0.1]
    #[arg(long, value_name = "M")]
    pub depth_min: Option<f32>,
    /// Depths over this (metres) are not fused; also the raycast's range [default: 4]
    #[arg(long, value_name = "M")]
    pub depth_max: Option<f32>,
    /// The running weight's cap (the model can still change after this many observations) [default: 64]
    #[arg(long, value_name = "W")]
    pub weight_cap: Option<f32>,
    /// Most blocks of 8^3 voxels the volume holds (bounds its memory) [default: 65536]
    #[arg(long, value_name = "N")]
    pub blocks: Option<u32>,
    /// Voxels with a weight under this are not meshed
    #[arg(long, value_name = "W", default_value_t = 0.0)]
    pub min_weight: f32,
}

impl VolumeArgs {
    /// The volume's parameters, checked (bad values are usage errors).
    pub fn params(&self) -> CliResult<TsdfParams> {
        let voxel = self.voxel.unwrap_or(0.01);
        let d = TsdfParams::default();
        let p = TsdfParams {
            voxel_size: voxel,
            truncation: self.truncation.unwrap_or(4.0 * voxel),
            depth_min: self.depth_min.unwrap_or(d.depth_min),
            depth_max: self.depth_max.unwrap_or(d.depth_max),
            weight_cap: self.weight_cap.unwrap_or(d.weight_cap),
            block_budget: self.blocks.unwrap_or(d.block_budget),
        };
        self.check(p)
    }

    /// The parameters of a volume loaded from `file` (named `what` in messages): the file's,
    /// with the depth range and the block budget the flags give; a voxel size, truncation or
    /// weight cap given that differs from the file's is a usage error (they are the stored
    /// field's meaning).
    pub fn params_for(&self, file: &TsdfParams, what: &str) -> CliResult<TsdfParams> {
        for (flag, given, stored) in [("--voxel", self.voxel, file.voxel_size), ("--truncation", self.truncation, file.truncation), ("--weight-cap", self.weight_cap, file.weight_cap)] {
            if let Some(v) = given.filter(|&v| v != stored) {
                return Err(CliError::usage(format!("{flag} {v}: {what} was made with {flag} {stored}, which it keeps (leave the flag out)")));
            }
        }
        let p = TsdfParams {
            depth_min: self.depth_min.unwrap_or(file.depth_min),
            depth_max: self.depth_max.unwrap_or(file.depth_max),
            block_budget: self.blocks.unwrap_or(file.block_budget),
            ..*file
        };
        self.check(p)
    }

    fn check(&self, p: TsdfParams) -> CliResult<TsdfParams> {
        p.validate().map_err(|e| CliError::usage(e.to_string()))?;
        if !(self.min_weight.is_finite() && self.min_weight >= 0.0) {
            return Err(CliError::usage(format!("--min-weight {}: need a weight >= 0", self.min_weight)));
        }
        Ok(p)
    }
}

/// Which frames of a sequence a command uses (`fuse` and `reconstruct` take the same).
#[derive(clap::Args, Debug, Clone)]
pub struct FrameArgs {
    /// Start at frame N (0 is the first)
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub start: usize,
    /// Use every N-th frame
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub every: usize,
    /// Use at most N frames
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
}

impl FrameArgs {
    /// A step of 0 is a usage error (checked before any file is read).
    pub fn check(&self) -> CliResult<()> {
        if self.every == 0 {
            return Err(CliError::usage("--every must be at least 1"));
        }
        Ok(())
    }

    /// The indices of the frames used, of `n`.
    pub fn pick(&self, n: usize) -> Vec<usize> {
        (self.start.min(n)..n).step_by(self.every.max(1)).take(self.limit.unwrap_or(usize::MAX)).collect()
    }

    /// The frames used, for a checkpoint's record of its run.
    pub fn describe(&self, picked: &[usize]) -> String {
        format!("frames {} from {} every {} ({:?} .. {:?})", picked.len(), self.start, self.every, picked.first(), picked.last())
    }
}

/// Checkpoints of a long run (`fuse` and `reconstruct` take the same).
#[derive(clap::Args, Debug, Clone)]
pub struct CheckpointArgs {
    /// Every N frames, save the run so far (volume, trajectory, frames) to the checkpoint file,
    /// atomically: a run stopped at any moment (killed, the machine lost) continues from there
    /// with --resume
    #[arg(long, value_name = "N")]
    pub checkpoint_every: Option<usize>,
    /// Continue the run from the checkpoint file when there is one (the same command and flags;
    /// a checkpoint of another run is an error), else start it
    #[arg(long)]
    pub resume: bool,
    /// The checkpoint file [default: OUT/checkpoint.safetensors]
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
}

impl CheckpointArgs {
    pub fn check(&self) -> CliResult<()> {
        if self.checkpoint_every == Some(0) {
            return Err(CliError::usage("--checkpoint-every must be at least 1"));
        }
        if let Some(f) = &self.checkpoint {
            check_out_file(f, "--checkpoint file")?;
        }
        Ok(())
    }

    /// The checkpoint file of a run writing into `out`.
    pub fn path(&self, out: &Path) -> PathBuf {
        self.checkpoint.clone().unwrap_or_else(|| out.join("checkpoint.safetensors"))
    }

    /// Whether a checkpoint is due after `done` frames of `total`.
    pub fn due(&self, done: usize, total: usize) -> bool {
        self.checkpoint_every.is_some_and(|n| done % n == 0 && done < total)
    }

    /// The checkpoint to resume from: `None` without --resume or when there is none yet.
    pub fn to_resume(&self, out: &Path) -> Option<PathBuf> {
        let p = self.path(out);
        (self.resume && p.exists()).then_some(p)
    }
}

/// Host memory over a long run: this process's resident memory sampled after each frame.
#[derive(Debug, Default)]
pub struct MemoryTrace {
    /// (frame count, bytes) at the first frame, then at each of about 20 points of the run.
    pub samples: Vec<(usize, u64)>,
    /// After the warm-up (a tenth of the run, at most 100 frames): (frame count, bytes).
    pub warm: Option<(usize, u64)>,
    pub max_after_warm: u64,
    pub last: u64,
}

impl MemoryTrace {
    /// Records the resident memory after `done` frames of `total`.
    pub fn sample(&mut self, done: usize, total: usize) {
        let Some(b) = drnet_wgpu::gpu::memory::host_rss_bytes() else { return };
        let warm_at = (total / 10).clamp(1, 100);
        if done == warm_at || (self.warm.is_none() && done > warm_at) {
            self.warm = Some((done, b));
        }
        if self.warm.is_some() {
            self.max_after_warm = self.max_after_warm.max(b);
        }
        if self.samples.is_empty() || done % (total / 20).max(1) == 0 || done == total {
            self.samples.push((done, b));
        }
        self.last = b;
    }

    /// One line for the run's figures, when there were samples.
    pub fn line(&self) -> Option<String> {
        let (w, b) = self.warm?;
        Some(format!(
            "host memory (resident): {} after {w} frames (warm-up), at most {} after it, {} at the end ({:+.1} MiB)",
            mib(b),
            mib(self.max_after_warm),
            mib(self.last),
            (self.last as f64 - b as f64) / 1048576.0
        ))
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "warm_frames": self.warm.map(|w| w.0),
            "warm_bytes": self.warm.map(|w| w.1),
            "max_after_warm_bytes": self.max_after_warm,
            "end_bytes": self.last,
            "samples": self.samples.iter().map(|&(f, b)| serde_json::json!([f, b])).collect::<Vec<_>>(),
        })
    }
}

/// Help of the subcommands' `--max-memory`.
pub const MAX_MEMORY_HELP: &str = "Refuse, before any work, a run whose device memory (weights, activations, \
buffers) would exceed SIZE (bytes, or with a unit: 800M, 4G, 1.5GiB); without it the device's own limits apply \
(on a CPU adapter the host memory available)";

/// A byte count: a number, optionally followed by K, M, G or T (powers of 1024; "B", "iB"
/// and "MB"-style suffixes are read the same).
pub fn parse_size(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let split = t.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let v: f64 = num.parse().map_err(|_| format!("'{s}' is not a size (a number with an optional K, M, G or T)"))?;
    let unit = unit.trim().to_ascii_uppercase();
    let unit = unit.trim_end_matches('B').trim_end_matches('I');
    let mul = match unit {
        "" => 1u64,
        "K" => 1 << 10,
        "M" => 1 << 20,
        "G" => 1 << 30,
        "T" => 1 << 40,
        _ => return Err(format!("'{s}': unknown unit (K, M, G or T)")),
    };
    let b = v * mul as f64;
    if !(b.is_finite() && b >= 1.0 && b < u64::MAX as f64) {
        return Err(format!("'{s}' is not a positive size"));
    }
    Ok(b as u64)
}

impl AnswerArgs {
    /// `engine` set up as the flags ask (`--scale` as `default_scale` when not given).
    pub fn apply(&self, engine: Engine, default_scale: ScaleArg) -> CliResult<Engine> {
        let regression = match self.mode_window {
            Some(radius) => Regression::ModeWindow { radius },
            None => Regression::SoftArgmax,
        };
        let median = self.median.map(|r| MedianFilter::new(r).map_err(|e| CliError::usage(format!("--median: {e}")))).transpose()?;
        let engine = match self.scale.unwrap_or(default_scale) {
            ScaleArg::Auto => engine.with_auto_scale(true),
            ScaleArg::Fixed(s) => engine.with_scale(s).map_err(|e| CliError::usage(format!("--scale: {e}")))?,
        };
        let engine = engine.with_winograd(winograd_from_env()?)?;
        Ok(engine.with_regression(regression).with_subpixel(self.subpixel).with_median(median).with_max_memory(self.max_memory))
    }
}

/// The convolution algorithms `DRNET_WINOGRAD` asks for (`default`, `off`, `f2`, `f4`;
/// unset or empty: the default, [`Engine::with_winograd`]), a usage error for anything else.
fn winograd_from_env() -> CliResult<Winograd> {
    match std::env::var("DRNET_WINOGRAD") {
        Ok(v) if !v.trim().is_empty() => v.parse().map_err(|e: Error| CliError::usage(format!("DRNET_WINOGRAD: {e}"))),
        _ => Ok(Winograd::Default),
    }
}

/// How an engine makes its answer, for the subcommands' weights line: its scale when not 1
/// ("network at scale S; "), "regression ..." and its post-processing, in order ("; sub-pixel refinement ...", "; weighted median ..."),
/// then the convolution algorithms when not the default.
pub fn answer_desc(engine: &Engine) -> String {
    let mut s = String::new();
    if engine.auto_scale() {
        let c: Vec<String> = drnet_wgpu::engine::AUTO_SCALES.iter().map(|m| format!("{}", m * engine.scale())).collect();
        s += &format!("network at the scale of {} whose views agree best (auto); ", c.join(" or "));
    } else if engine.scale() != 1.0 {
        s += &format!("network at scale {}; ", engine.scale());
    }
    s += &format!("regression {}", engine.regression());
    if engine.subpixel() {
        s += &format!("; {}", drnet_wgpu::ops::subpixel::DESCRIPTION);
    }
    if let Some(f) = engine.median() {
        s += &format!("; {f}");
    }
    if engine.winograd() != Winograd::Default {
        s += &format!("; convolutions DRNET_WINOGRAD={}", engine.winograd());
    }
    s
}

/// The default weight file, looked up relative to the current folder and to the crate.
pub const DEFAULT_WEIGHTS: &str = "weights/drnet-default.safetensors";

/// An error for the user: one line, and the process's exit code.
#[derive(Debug)]
pub struct CliError {
    pub code: i32,
    pub message: String,
}

pub type CliResult<T> = std::result::Result<T, CliError>;

/// Joins a message onto one line.
fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

impl CliError {
    pub fn usage(m: impl AsRef<str>) -> CliError {
        CliError { code: EXIT_USAGE, message: one_line(m.as_ref()) }
    }

    pub fn failure(m: impl AsRef<str>) -> CliError {
        CliError { code: EXIT_FAILURE, message: one_line(m.as_ref()) }
    }

    /// A library error while writing an output: never the input's fault.
    pub fn output(e: Error) -> CliError {
        CliError::failure(format!("cannot write output {e}"))
    }
}

impl From<Error> for CliError {
    fn from(e: Error) -> CliError {
        let code = match &e {
            Error::InvalidArgument(_)
            | Error::Shape { .. }
            | Error::Weights(_)
            | Error::Io { .. }
            | Error::Image { .. }
            | Error::Dataset { .. }
            | Error::TensorTooLarge { .. }
            | Error::OutOfMemory { .. }
            | Error::AdapterNotFound { .. } => EXIT_USAGE,
            Error::NoAdapter { .. }
            | Error::RequestDevice { .. }
            | Error::AdapterTooWeak { .. }
            | Error::Gpu(_)
            | Error::Device { .. }
            | Error::DeviceLost { .. }
            | Error::SelfCheck { .. } => EXIT_FAILURE,
        };
        CliError { code, message: one_line(&e.to_string()) }
    }
}

/// Where the default weights are looked for, in order (no duplicates).
pub fn default_weight_candidates() -> Vec<PathBuf> {
    let mut v = vec![PathBuf::from(DEFAULT_WEIGHTS)];
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_WEIGHTS);
    let same = std::env::current_dir().map(|d| d.join(DEFAULT_WEIGHTS) == crate_dir).unwrap_or(false);
    if !same {
        v.push(crate_dir);
    }
    v
}

/// The weight file to load: `arg` (which must exist) or the default weights.
pub fn resolve_weights(arg: Option<&Path>) -> CliResult<PathBuf> {
    if let Some(p) = arg {
        if !p.exists() {
            return Err(CliError::usage(format!("weight file '{}' does not exist", p.display())));
        }
        if !p.is_file() {
            return Err(CliError::usage(format!("weight file '{}' is not a file", p.display())));
        }
        return Ok(p.to_path_buf());
    }
    let candidates = default_weight_candidates();
    if let Some(p) = candidates.iter().find(|p| p.is_file()) {
        return Ok(p.clone());
    }
    let looked: Vec<String> = candidates.iter().map(|p| format!("'{}'", p.display())).collect();
    Err(CliError::usage(format!(
        "no --weights given and the default weights were not found (looked for {}); pass a weight file \
         with --weights FILE (weights-tools/export.py writes one)",
        looked.join(" and ")
    )))
}

/// The adapter choice: `--adapter`, else `DRNET_ADAPTER`, else auto.
pub fn adapter_choice(arg: Option<&str>) -> AdapterChoice {
    match arg {
        Some(a) => match a.parse::<AdapterChoice>() {
            Ok(c) => c,
            Err(never) => match never {},
        },
        None => AdapterChoice::from_env(),
    }
}

/// Checks that output folder `dir` can be made and written, so that a bad output folder is
/// reported before any work is done, without creating it: [`ensure_out_dir`] creates it when
/// the first output is written. So a run that fails before then leaves nothing behind and
/// never removes a folder (another run may be writing into it).
pub fn prepare_out_dir(dir: &Path) -> CliResult<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(CliError::failure(format!("output folder '{}' exists and is not a folder", dir.display())));
    }
    // the folder, or the nearest folder above it that exists, must take new files
    let mut probe_dir = dir;
    while !probe_dir.exists() {
        match probe_dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => probe_dir = p,
            _ => {
                probe_dir = Path::new(".");
                break;
            }
        }
    }
    if !probe_dir.is_dir() {
        return Err(CliError::failure(format!(
            "cannot create output folder '{}': '{}' is not a folder",
            dir.display(),
            probe_dir.display()
        )));
    }
    let probe = probe_dir.join(format!("{}write-test-{}", io::TEMP_PREFIX, std::process::id()));
    match OpenOptions::new().write(true).create_new(true).open(&probe) {
        Ok(f) => {
            drop(f);
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) if probe_dir == dir => Err(CliError::failure(format!("output folder '{}' cannot be written: {e}", dir.display()))),
        Err(e) => Err(CliError::failure(format!(
            "cannot create output folder '{}': '{}' cannot be written: {e}",
            dir.display(),
            probe_dir.display()
        ))),
    }
}

/// Creates output folder `dir` (and its parents) if it is not there: called right before an
/// output is written (idempotent, so runs writing into one folder do not race).
pub fn ensure_out_dir(dir: &Path) -> CliResult<()> {
    std::fs::create_dir_all(dir).map_err(|e| CliError::failure(format!("cannot create output folder '{}': {e}", dir.display())))
}

/// Checks that the folder of an output file (e.g. `--json FILE`) exists and can be written.
pub fn check_out_file(path: &Path, what: &str) -> CliResult<()> {
    if path.is_dir() {
        return Err(CliError::usage(format!("{what} '{}' is a folder, expected a file name", path.display())));
    }
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(CliError::failure(format!(
            "cannot write {what} '{}': folder '{}' does not exist",
            path.display(),
            dir.display()
        )));
    }
    prepare_out_dir(dir).map_err(|e| CliError::failure(format!("cannot write {what} '{}': {}", path.display(), e.message)))
}

/// A loaded stereo pair of equal size.
pub struct LoadedPair {
    pub left: RgbImage,
    pub right: RgbImage,
}

impl LoadedPair {
    pub fn width(&self) -> usize {
        self.left.width
    }
    pub fn height(&self) -> usize {
        self.left.height
    }
}

/// An image's size from its header, without decoding it, checked against the size limits
/// ([`io::image_size`]).
pub fn image_size(path: &Path) -> CliResult<(u32, u32)> {
    Ok(io::image_size(path)?)
}

/// Checks, from the headers only, that both images of a pair can be read and have one size:
/// bad input is reported before the device and the weights are loaded.
pub fn check_pair_headers(left: &Path, right: &Path) -> CliResult<(u32, u32)> {
    let l = image_size(left)?;
    let r = image_size(right)?;
    if l != r {
        return Err(CliError::from(Error::Image {
            path: right.to_path_buf(),
            message: format!(
                "right image is {}x{} but left image {} is {}x{}; a stereo pair must have equal sizes",
                r.0,
                r.1,
                left.display(),
                l.0,
                l.1
            ),
        }));
    }
    Ok(l)
}

/// Loads both images of a pair and checks that their sizes match.
pub fn load_pair(left: &Path, right: &Path) -> CliResult<LoadedPair> {
    let l = io::load_rgb(left)?;
    let r = io::load_rgb(right)?;
    io::check_same_size(left, &l, right, &r)?;
    if l.width == 0 || l.height == 0 {
        return Err(CliError::usage(format!("{}: empty image", left.display())));
    }
    Ok(LoadedPair { left: l, right: r })
}

/// A progress bar over `n` items on stderr (hidden when stderr is not a terminal).
pub fn progress_bar(n: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template("{spinner} {msg} [{bar:30}] {pos}/{len} {elapsed_precise} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb.enable_steady_tick(Duration::from_millis(200));
    pb
}

/// A spinner with a message on stderr (hidden when stderr is not a terminal).
pub fn spinner(msg: &str) -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    pb.set_style(
        ProgressStyle::with_template("{spinner} {msg} {elapsed}").unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    pb.set_message(msg.to_string());
    pb.enable_steady_tick(Duration::from_millis(200));
    pb
}

/// Prints a line to stdout without tearing the progress bar.
pub fn out_line(pb: &ProgressBar, line: &str) {
    pb.suspend(|| say!("{line}"));
}

/// Prints a status line to stderr without tearing the progress bar.
pub fn note(pb: &ProgressBar, line: &str) {
    pb.suspend(|| {
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), "{line}");
    });
}

/// Bytes as MiB (GiB from 10 GiB) with one decimal, as the library's messages give them.
pub use drnet_wgpu::error::mib;

/// A file name made of a pair name (folders flattened with '_').
pub fn flat_name(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| if c == '/' || c == '\\' || c == ':' || c.is_control() { '_' } else { c })
        .collect();
    let s = s.trim_matches('_').to_string();
    if s.is_empty() {
        "pair".to_string()
    } else {
        s
    }
}

/// The median of `v` (mean of the middle two for an even count); 0 when empty.
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// `--scale` for the subcommands that run the network at one scale throughout (`bench`,
/// `reconstruct`): a number, 1 when not given.
pub fn one_scale(answer: &AnswerArgs, command: &str) -> CliResult<()> {
    if answer.scale == Some(ScaleArg::Auto) {
        return Err(CliError::usage(format!("--scale auto is for infer and eval: {command} runs the network at one scale (give a number)")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_odd_even_empty() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(median(&[]), 0.0);
    }

    #[test]
    fn flat_names() {
        assert_eq!(flat_name("TRAIN/A/0000/0006"), "TRAIN_A_0000_0006");
        assert_eq!(flat_name("/"), "pair");
        assert_eq!(flat_name("000000_10"), "000000_10");
    }

    #[test]
    fn library_errors_map_to_exit_codes() {
        let e: CliError = Error::InvalidArgument("x\ny".into()).into();
        assert_eq!(e.code, EXIT_USAGE);
        assert_eq!(e.message, "invalid argument: x y");
        let e: CliError = Error::Gpu("lost".into()).into();
        assert_eq!(e.code, EXIT_FAILURE);
    }
}

