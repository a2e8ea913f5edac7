//! `drnet-wgpu infer`: disparity (and depth, point cloud) of one or many stereo pairs.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::ValueEnum;
use drnet_wgpu::io::{self, Camera, FloatMap, PlyFormat};
use drnet_wgpu::{datasets, Engine, InferOptions};

use super::{check_pair_headers, ensure_out_dir, flat_name, load_pair, note, out_line, prepare_out_dir, progress_bar, spinner, CliError, CliResult};

const ABOUT: &str = "Disparity of rectified stereo pairs (and depth and a point cloud with --focal/--baseline)";

const LONG_ABOUT: &str = "\
Runs StereoDRNet on rectified stereo pairs and writes, for each pair (named after the left image):
  <stem>_disp.png        disparity as a KITTI 16-bit PNG (value = disparity x 256, 0 = invalid)
  <stem>_disp.pfm        disparity as float PFM (pixels)
  <stem>_disp_color.png  colour-mapped disparity (Turbo; the range is printed)
  <stem>_occ.png         occlusion probability x 255 (models with refinement)
  <stem>_conf.png        confidence x 255: the network's certainty of each pixel's disparity
                         (the mass of its disparity distribution within 2 px of the answer)
  <stem>_disp_right.pfm  the right view's disparity (float PFM; --outputs right)

With --lr-check PX the left disparity is kept only where the right view agrees within PX px
(|dL(x) - dR(x - dL(x))|, the right view from the network's last head); the others are written
as invalid (0) in every output, and the share removed is printed.and with --focal and --baseline:
  <stem>_depth.png       depth as a 16-bit PNG in millimetres (0 = invalid, saturates at 65.535 m)
  <stem>_depth.pfm       depth as float PFM (metres)
  <stem>.ply             coloured point cloud (metres, left camera frame)

The maximum disparity is fixed by the weight file's config (its cost volume and filters were
trained for it) and is printed; --maxdisp only checks that the weights match.";

const EXAMPLES: &str = "\
Examples:
  drnet-wgpu infer left.png right.png
  drnet-wgpu infer left.png right.png --out results --focal 721.5 --baseline 0.54
  drnet-wgpu infer --left-dir image_2 --right-dir image_3 --out results --outputs disp,color
  drnet-wgpu infer --list pairs.txt --weights my.safetensors --adapter cpu";

/// One kind of output file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub enum OutputKind {
    /// <stem>_disp.png (KITTI 16-bit)
    Disp,
    /// <stem>_disp.pfm
    Pfm,
    /// <stem>_disp_color.png
    Color,
    /// <stem>_occ.png (models with refinement)
    Occ,
    /// <stem>_conf.png (confidence x 255)
    Conf,
    /// <stem>_disp_right.pfm (the right view's disparity; not among the defaults)
    Right,
    /// <stem>_depth.png and <stem>_depth.pfm (needs --focal, --baseline)
    Depth,
    /// <stem>.ply (needs --focal, --baseline)
    Ply,
}

#[derive(clap::Args, Debug)]
#[command(about = ABOUT, long_about = LONG_ABOUT, after_help = EXAMPLES)]
pub struct Args {
    /// Left image (PNG or JPEG; 8 or 16 bit; RGB or grey)
    #[arg(value_name = "LEFT", required_unless_present_any = ["left_dir", "list"], requires = "right",
          conflicts_with_all = ["left_dir", "list"])]
    pub left: Option<PathBuf>,
    /// Right image, the same size as the left
    #[arg(value_name = "RIGHT")]
    pub right: Option<PathBuf>,
    /// Folder of left images (pairs are matched by file name with --right-dir)
    #[arg(long, value_name = "DIR", requires = "right_dir", conflicts_with = "list")]
    pub left_dir: Option<PathBuf>,
    /// Folder of right images
    #[arg(long, value_name = "DIR", requires = "left_dir")]
    pub right_dir: Option<PathBuf>,
    /// List file: one pair per line, 'left right [gt]' (paths relative to the list file; gt ignored)
    #[arg(long, value_name = "FILE")]
    pub list: Option<PathBuf>,
    /// Output folder (created if needed)
    #[arg(long, short, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    /// Outputs to write, comma separated [default: all that apply]
    #[arg(long, value_enum, value_delimiter = ',', value_name = "LIST")]
    pub outputs: Option<Vec<OutputKind>>,
    /// Focal length in pixels (with --baseline: depth and point cloud)
    #[arg(long, value_name = "PX", requires = "baseline")]
    pub focal: Option<f32>,
    /// Baseline in metres (with --focal)
    #[arg(long, value_name = "M", requires = "focal")]
    pub baseline: Option<f32>,
    /// Disparity range of the colour map [default: each map's own min and max]
    #[arg(long, value_names = ["MIN", "MAX"], num_args = 2)]
    pub color_range: Option<Vec<f32>>,
    /// Write the point cloud as ASCII PLY (default binary)
    #[arg(long)]
    pub ply_ascii: bool,
    /// Keep only the pixels whose right-view disparity agrees within PX px (left-right check);
    /// the others are written as invalid
    #[arg(long, value_name = "PX")]
    pub lr_check: Option<f32>,
    /// Print what the run will cost before it starts (device memory, and a time scaled from a
    /// small calibration run on this device) even for a small pair: it is printed by itself
    /// when the network's input is over 2 Mpx
    #[arg(long)]
    pub estimate: bool,
    /// Expected maximum disparity: fixed by the weights' config, so this only checks that
    /// the weight file was made for it
    #[arg(long, value_name = "N")]
    pub maxdisp: Option<u32>,
    #[command(flatten)]
    pub engine: super::EngineArgs,
}

/// A pair to run: its images and the stem of its output files.
#[derive(Clone, Debug)]
pub struct PairSpec {
    pub stem: String,
    pub left: PathBuf,
    pub right: PathBuf,
    /// (width, height) from the images' headers, once checked.
    pub size: (u32, u32),
}

fn is_image(p: &Path) -> bool {
    p.is_file()
        && p.extension().is_some_and(|e| {
            let e = e.to_ascii_lowercase();
            e == "png" || e == "jpg" || e == "jpeg"
        })
}

fn stem_of(p: &Path) -> String {
    flat_name(&p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default())
}

fn dir_pairs(left_dir: &Path, right_dir: &Path) -> CliResult<Vec<PairSpec>> {
    for d in [left_dir, right_dir] {
        if !d.is_dir() {
            return Err(CliError::usage(format!("'{}' is not a folder", d.display())));
        }
    }
    let read = |d: &Path| -> CliResult<Vec<PathBuf>> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| CliError::usage(format!("cannot read folder '{}': {e}", d.display())))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| is_image(p))
            .collect();
        v.sort();
        Ok(v)
    };
    let lefts = read(left_dir)?;
    if lefts.is_empty() {
        return Err(CliError::usage(format!("no PNG or JPEG images in '{}'", left_dir.display())));
    }
    lefts
        .into_iter()
        .map(|l| {
            let r = right_dir.join(l.file_name().unwrap_or_default());
            if !r.is_file() {
                return Err(CliError::usage(format!(
                    "no right image for '{}': '{}' does not exist (pairs are matched by file name)",
                    l.display(),
                    r.display()
                )));
            }
            Ok(PairSpec { stem: stem_of(&l), left: l, right: r, size: (0, 0) })
        })
        .collect()
}

/// The pairs the arguments name, with unique output stems.
pub fn pairs(args: &Args) -> CliResult<Vec<PairSpec>> {
    let pairs = if let (Some(l), Some(r)) = (&args.left, &args.right) {
        vec![PairSpec { stem: stem_of(l), left: l.clone(), right: r.clone(), size: (0, 0) }]
    } else if let (Some(l), Some(r)) = (&args.left_dir, &args.right_dir) {
        dir_pairs(l, r)?
    } else if let Some(list) = &args.list {
        let v = datasets::read_list_file(list)?;
        if v.is_empty() {
            return Err(CliError::usage(format!("{}: the list file names no pairs", list.display())));
        }
        v.into_iter().map(|p| PairSpec { stem: flat_name(&p.name), left: p.left, right: p.right, size: (0, 0) }).collect()
    } else {
        return Err(CliError::usage("give LEFT and RIGHT images, --left-dir and --right-dir, or --list FILE"));
    };
    let mut pairs = pairs;
    for p in &mut pairs {
        for (what, f) in [("left image", &p.left), ("right image", &p.right)] {
            if !f.exists() {
                return Err(CliError::usage(format!("{what} '{}' does not exist", f.display())));
            }
        }
        p.size = check_pair_headers(&p.left, &p.right)?;
    }
    let mut seen = BTreeSet::new();
    for p in &pairs {
        if !seen.insert(p.stem.clone()) {
            return Err(CliError::usage(format!(
                "two pairs would write the same output files '{}_*' (left images with the same name)",
                p.stem
            )));
        }
    }
    Ok(pairs)
}

/// The outputs to write, checked against the camera and the model.
fn output_kinds(args: &Args, refinement: bool) -> CliResult<Vec<OutputKind>> {
    let has_cam = args.focal.is_some();
    match &args.outputs {
        None => Ok(OutputKind::value_variants()
            .iter()
            .copied()
            .filter(|k| match k {
                OutputKind::Depth | OutputKind::Ply => has_cam,
                OutputKind::Occ => refinement,
                OutputKind::Right => false,
                _ => true,
            })
            .collect()),
        Some(v) => {
            let mut v = v.clone();
            v.sort();
            v.dedup();
            if !has_cam && v.iter().any(|k| matches!(k, OutputKind::Depth | OutputKind::Ply)) {
                return Err(CliError::usage("--outputs depth and ply need --focal PX and --baseline M"));
            }
            if !refinement && v.contains(&OutputKind::Occ) {
                return Err(CliError::usage(
                    "--outputs occ: this weight file's model has no refinement network, so no occlusion output",
                ));
            }
            if v.is_empty() {
                return Err(CliError::usage("--outputs is empty"));
            }
            Ok(v)
        }
    }
}

fn camera(args: &Args) -> CliResult<Option<Camera>> {
    match (args.focal, args.baseline) {
        (Some(f), Some(b)) => {
            if !(f.is_finite() && f > 0.0) {
                return Err(CliError::usage(format!("--focal must be a positive number of pixels, got {f}")));
            }
            if !(b.is_finite() && b > 0.0) {
                return Err(CliError::usage(format!("--baseline must be a positive number of metres, got {b}")));
            }
            // depth = focal x baseline / disparity must be a float for every disparity the
            // outputs hold (1/256 px, the KITTI PNG's step, to 65535/256 px)
            let fb = f as f64 * b as f64;
            let (near, far) = (fb / (65535.0 / 256.0), fb * 256.0);
            if !(near >= f32::MIN_POSITIVE as f64 && far <= f32::MAX as f64) {
                return Err(CliError::usage(format!(
                    "--focal {f:e} x --baseline {b:e} gives depths from {near:.3e} to {far:.3e} m, which do not fit a \
                     float: give the focal length in pixels and the baseline in metres"
                )));
            }
            Ok(Some(Camera::new(f, b)))
        }
        _ => Ok(None),
    }
}

fn color_range(args: &Args) -> CliResult<Option<(f32, f32)>> {
    match args.color_range.as_deref() {
        None => Ok(None),
        Some([lo, hi]) if lo.is_finite() && hi.is_finite() && lo < hi => Ok(Some((*lo, *hi))),
        Some(v) => Err(CliError::usage(format!("--color-range needs MIN < MAX, got {v:?}"))),
    }
}

/// What was done for one pair.
struct PairReport {
    width: usize,
    height: usize,
    padded: (u32, u32),
    /// With the automatic scale: which one it kept, and why.
    auto: Option<String>,
    /// With --lr-check: the share of pixels it removed.
    lr: Option<String>,
    build_ms: f64,
    infer_ms: f64,
    range: Option<(f32, f32)>,
    written: Vec<String>,
    /// What the outputs lack (no valid depth, saturated depths), for a warning.
    warnings: Vec<String>,
}

struct Job<'a> {
    engine: &'a Engine,
    out: &'a Path,
    kinds: &'a [OutputKind],
    cam: Option<Camera>,
    color_range: Option<(f32, f32)>,
    ply: PlyFormat,
    lr_check: Option<f32>,
}

/// What `infer` asks of the engine for the outputs `kinds`.
fn infer_options(kinds: &[OutputKind], lr_check: Option<f32>) -> InferOptions {
    InferOptions {
        confidence: kinds.contains(&OutputKind::Conf),
        right_disparity: kinds.contains(&OutputKind::Right) || lr_check.is_some(),
        ..Default::default()
    }
}

fn run_pair(job: &Job, p: &PairSpec) -> CliResult<PairReport> {
    let pair = load_pair(&p.left, &p.right)?;
    let (w, h) = (pair.width(), pair.height());
    let opts = infer_options(job.kinds, job.lr_check);
    let t = Instant::now();
    job.engine.with_graph(h as u32, w as u32, job.engine.graph_options_for(&opts), |_| Ok(()))?;
    let build_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    let out = job.engine.infer(&pair.left, &pair.right, &opts)?;
    let infer_ms = t.elapsed().as_secs_f64() * 1e3;
    let fit = drnet_wgpu::engine::network_size(h as u32, w as u32, out.scale);
    let (hp, wp) = job.engine.config().padded(fit.0, fit.1);
    let auto = (!out.scale_trials.is_empty()).then(|| {
        let t: Vec<String> = out.scale_trials.iter().map(|(s, lr)| format!("{lr:.2} px at {s}")).collect();
        format!("scale {} chosen (views disagree by {})", out.scale, t.join(", "))
    });
    // the top of the answer's range as the network saw it, against the top of what it covers
    let reaches_top = out.range_top() > job.engine.disparity_limit();
    let maxdisp = job.engine.config().maxdisp;
    let mut left = out.disparity.clone();
    let lr_note = match (job.lr_check, &out.disparity_right) {
        (Some(px), Some(right)) => {
            let off = drnet_wgpu::metrics::lr_discrepancy(&left, right, w);
            let mut masked = 0usize;
            for (d, e) in left.iter_mut().zip(&off) {
                if !(*e <= px) {
                    *d = 0.0;
                    masked += 1;
                }
            }
            Some(format!("left-right check removed {:.1} % (views more than {px} px apart)", 100.0 * masked as f64 / left.len().max(1) as f64))
        }
        _ => None,
    };
    let disp = FloatMap::new(w, h, left)?;
    ensure_out_dir(job.out)?;
    let path = |suffix: &str| job.out.join(format!("{}{suffix}", p.stem));
    let mut written = Vec::new();
    let mut warnings = Vec::new();
    if reaches_top {
        warnings.push(format!(
            "the disparities reach the top of what the network covers at scale {} (maxdisp {maxdisp} px there): \
             if the pair's true disparities are larger, they are wrong; --scale {} covers twice the range",
            out.scale,
            out.scale / 2.0
        ));
    }
    let mut range = disp.valid_range();
    if range.is_none() {
        warnings.push("no pixel has a valid disparity: every output map is empty".to_string());
    }
    for k in job.kinds {
        match k {
            OutputKind::Disp => {
                let f = path("_disp.png");
                io::write_kitti_disparity(&f, &disp).map_err(CliError::output)?;
                written.push(format!("{} (KITTI 16-bit: disparity x 256)", f.display()));
            }
            OutputKind::Pfm => {
                let f = path("_disp.pfm");
                io::write_pfm_map(&f, &disp).map_err(CliError::output)?;
                written.push(format!("{} (float disparity, px)", f.display()));
            }
            OutputKind::Color => {
                let f = path("_disp_color.png");
                let (lo, hi) = io::write_disparity_color(&f, &disp, job.color_range).map_err(CliError::output)?;
                range = Some((lo, hi));
                written.push(format!("{} (Turbo colour map, {lo:.2} px = blue .. {hi:.2} px = red)", f.display()));
            }
            OutputKind::Occ => {
                if let Some(occ) = &out.occlusion {
                    let f = path("_occ.png");
                    io::write_probability_png(&f, &FloatMap::new(w, h, occ.clone())?).map_err(CliError::output)?;
                    written.push(format!("{} (occlusion probability x 255)", f.display()));
                }
            }
            OutputKind::Right => {
                if let Some(right) = &out.disparity_right {
                    let f = path("_disp_right.pfm");
                    io::write_pfm_map(&f, &FloatMap::new(w, h, right.clone())?).map_err(CliError::output)?;
                    written.push(format!("{} (the right view's float disparity, px)", f.display()));
                }
            }
            OutputKind::Conf => {
                if let Some(conf) = &out.confidence {
                    let f = path("_conf.png");
                    io::write_probability_png(&f, &FloatMap::new(w, h, conf.clone())?).map_err(CliError::output)?;
                    written.push(format!("{} (confidence x 255)", f.display()));
                }
            }
            OutputKind::Depth => {
                if let Some(cam) = &job.cam {
                    let depth = io::disparity_to_depth(&disp, cam);
                    let valid = depth.data.iter().filter(|z| z.is_finite()).count();
                    let far = depth.data.iter().filter(|z| z.is_finite() && **z > 65.535).count();
                    let near = depth.data.iter().filter(|z| z.is_finite() && **z < 0.0005).count();
                    if valid == 0 {
                        warnings.push("no pixel has a valid depth: the depth maps are empty".to_string());
                    }
                    for (n, what) in [(far, "beyond 65.535 m and saturate"), (near, "under 0.5 mm and read as 1 mm")] {
                        if n > 0 {
                            warnings.push(format!(
                                "{n} of {valid} depths are {what} in the 16-bit depth PNG (the PFM holds them; \
                                 check that --focal is in pixels and --baseline in metres)"
                            ));
                        }
                    }
                    let f = path("_depth.png");
                    io::write_depth_png_mm(&f, &depth).map_err(CliError::output)?;
                    written.push(format!("{} (16-bit depth, mm)", f.display()));
                    let f = path("_depth.pfm");
                    io::write_depth_pfm(&f, &depth).map_err(CliError::output)?;
                    written.push(format!("{} (float depth, m)", f.display()));
                }
            }
            OutputKind::Ply => {
                if let Some(cam) = &job.cam {
                    let f = path(".ply");
                    let n = io::write_point_cloud_ply(&f, &disp, Some(&pair.left), cam, job.ply)
                        .map_err(CliError::output)?;
                    written.push(format!("{} ({n} points)", f.display()));
                    if n == 0 {
                        warnings.push("the point cloud has no point (no valid depth)".to_string());
                    }
                }
            }
        }
    }
    Ok(PairReport { width: w, height: h, padded: (wp, hp), auto, lr: lr_note, build_ms, infer_ms, range, written, warnings })
}

pub fn run(args: Args) -> CliResult<()> {
    let pairs = pairs(&args)?;
    let cam = camera(&args)?;
    let crange = color_range(&args)?;
    // checked, not created: the folder is made when the first output is written, so a run
    // that fails before (no adapter, bad weights) leaves nothing behind and removes nothing
    prepare_out_dir(&args.out)?;
    run_into(&args, pairs, cam, crange)
}

/// Networks over this many pixels (about 1920x1088) get a cost estimate before they run.
const ESTIMATE_ABOVE_PX: u64 = 2_100_000;

fn run_into(args: &Args, pairs: Vec<PairSpec>, cam: Option<Camera>, crange: Option<(f32, f32)>) -> CliResult<()> {
    let (weights, gpu, engine) = args.engine.load(super::ScaleArg::Auto)?;
    let cfg = engine.config().clone();
    if let Some(m) = args.maxdisp {
        if m != cfg.maxdisp {
            return Err(CliError::usage(format!(
                "--maxdisp {m} was asked for, but '{}' was trained with maxdisp {} (it is fixed by the \
                 weights' config: use a weight file exported with maxdisp {m})",
                weights.display(),
                cfg.maxdisp
            )));
        }
    }
    let kinds = output_kinds(args, cfg.refinement)?;
    if let Some(px) = args.lr_check {
        if !(px.is_finite() && px > 0.0) {
            return Err(CliError::usage(format!("--lr-check must be a positive number of pixels, got {px}")));
        }
    }
    // every size the pairs have fits the device (memory, texture limits) before any is decoded
    let sizes: BTreeSet<(u32, u32)> = pairs.iter().map(|p| p.size).collect();
    for &(w, h) in &sizes {
        engine.check_size(h, w)?;
    }
    say!("adapter: {}", gpu.describe_with_driver());
    say!(
        "weights: {} (maxdisp {} from the weights' config, {}); {}",
        weights.display(),
        cfg.maxdisp,
        if cfg.refinement { "with refinement" } else { "no refinement" },
        super::answer_desc(&engine)
    );
    // a long run says what it will cost first: the largest pair's
    let largest = sizes.iter().copied().max_by_key(|&(w, h)| w as u64 * h as u64);
    let mut about = None;
    if let Some((w, h)) = largest {
        let (fh, fw) = drnet_wgpu::engine::network_size(h, w, engine.scale());
        if args.estimate || fh as u64 * fw as u64 > ESTIMATE_ABOVE_PX {
            let sp = spinner("estimating the run's cost (a small calibration run)");
            let e = engine.estimate(h, w, &infer_options(&kinds, args.lr_check))?;
            sp.finish_and_clear();
            let ((ch, cw), _, cal_s) = e.calibration;
            let secs = |s: f64| if s < 10.0 { format!("{s:.1}") } else { format!("{s:.0}") };
            let auto = if e.seconds_max > e.seconds { format!(", up to {} s with the automatic scale's second size", secs(e.seconds_max)) } else { String::new() };
            say!(
                "estimate for the {w}x{h} pair: about {} s a run{auto}; {:.1} GMac; device memory {} (the plan; host memory on a CPU adapter) \
                 (from a {cw}x{ch} calibration run of {:.2} s)",
                secs(e.seconds),
                e.macs as f64 / 1e9,
                drnet_wgpu::error::mib(e.device_bytes),
                cal_s
            );
            about = Some(e.seconds_max);
        }
    }
    let job = Job {
        engine: &engine,
        out: &args.out,
        kinds: &kinds,
        cam,
        color_range: crange,
        ply: if args.ply_ascii { PlyFormat::Ascii } else { PlyFormat::BinaryLittleEndian },
        lr_check: args.lr_check,
    };
    let start = Instant::now();
    let many = pairs.len() > 1;
    let pb = if many {
        progress_bar(pairs.len() as u64, "infer")
    } else {
        match about {
            Some(s) => spinner(&format!("{}: running the network (estimate: up to {s:.0} s)", pairs[0].stem)),
            None => spinner(&format!("{}: running the network", pairs[0].stem)),
        }
    };
    let mut infer_total = 0.0;
    for p in &pairs {
        let r = run_pair(&job, p)?;
        infer_total += r.infer_ms;
        let build = if r.build_ms >= 1.0 { format!(", graph built in {:.0} ms", r.build_ms) } else { String::new() };
        let range = r.range.map_or("no valid pixel".to_string(), |(lo, hi)| format!("disparity {lo:.2} .. {hi:.2} px"));
        let auto = r.auto.as_ref().map_or(String::new(), |a| format!(", {a}"));
        let range = match &r.lr {
            Some(lr) => format!("{range}, {lr}"),
            None => range,
        };
        out_line(
            &pb,
            &format!(
                "{}: {}x{} (network at {}x{}{auto}), inference {:.1} ms{build}, {range}",
                p.stem, r.width, r.height, r.padded.0, r.padded.1, r.infer_ms
            ),
        );
        if !many {
            for f in &r.written {
                out_line(&pb, &format!("  wrote {f}"));
            }
        }
        for w in &r.warnings {
            note(&pb, &format!("warning: {}: {w}", p.stem));
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    if many {
        say!(
            "{} pairs in {secs:.1} s ({:.1} ms inference per pair on average); outputs in {}",
            pairs.len(),
            infer_total / pairs.len() as f64,
            args.out.display()
        );
    } else {
        say!("total time {:.1} s", secs);
    }
    Ok(())
}
