//! `drnet-wgpu eval`: accuracy on a stereo dataset (KITTI, Middlebury, ETH3D, SceneFlow, list).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::ValueEnum;
use drnet_wgpu::datasets::{self, Layout};
use drnet_wgpu::io::{self, FloatMap};
use drnet_wgpu::metrics::{Accumulator, Metrics, BAD_THRESHOLDS};
use drnet_wgpu::InferOptions;
use serde_json::json;

use super::{check_out_file, check_pair_headers, ensure_out_dir, flat_name, load_pair, note, out_line, prepare_out_dir, progress_bar, CliError, CliResult};

const ABOUT: &str = "Accuracy on a dataset: EPE, D1, bad-1/2/3/4, RMSE on All and Noc pixels";

const LONG_ABOUT: &str = "\
Runs StereoDRNet on every pair of a dataset and compares with the ground truth, over All valid
pixels and over the non-occluded (Noc) ones where the dataset has a mask:
  EPE    mean absolute error (px)
  D1     % of pixels with error > 3 px and > 5 % of the ground truth (the KITTI rule)
  bad-N  % of pixels with error > N px, N = 1, 2, 3, 4
  RMSE   root mean square error (px)
The summary pools the pixels of every pair (as the KITTI development kit does); the mean of
the per-pair figures is given too.

Layouts (--layout auto recognises them from the folder):
  kitti2012   colored_0/, colored_1/, disp_occ/, disp_noc/ (16-bit PNG), in DIR or DIR/training
  kitti2015   image_2/, image_3/, disp_occ_0/, disp_noc_0/
  middlebury  scene folders with im0.png, im1.png, disp0GT.pfm, mask0nocc.png, calib.txt
  eth3d       the same files as middlebury (two-view training scenes)
  sceneflow   frames_cleanpass/ (or frames_finalpass/) and disparity/ (PFM)
  list        a file of lines 'left right gt' (gt: .pfm, or KITTI 16-bit PNG)";

const EXAMPLES: &str = "\
Examples:
  drnet-wgpu eval data/kitti2015 --layout kitti2015 --json kitti2015.json --csv kitti2015.csv
  drnet-wgpu eval data/MiddEval3/trainingQ --save-dir eval-out
  drnet-wgpu eval pairs.txt --layout list --weights my.safetensors
  drnet-wgpu eval data/sceneflow --filter TEST --limit 100";

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LayoutArg {
    Auto,
    Kitti2012,
    Kitti2015,
    Middlebury,
    Eth3d,
    Sceneflow,
    List,
}

impl LayoutArg {
    fn layout(self) -> Option<Layout> {
        match self {
            LayoutArg::Auto => None,
            LayoutArg::Kitti2012 => Some(Layout::Kitti2012),
            LayoutArg::Kitti2015 => Some(Layout::Kitti2015),
            LayoutArg::Middlebury => Some(Layout::Middlebury2014),
            LayoutArg::Eth3d => Some(Layout::Eth3d),
            LayoutArg::Sceneflow => Some(Layout::SceneFlow),
            LayoutArg::List => Some(Layout::List),
        }
    }
}

#[derive(clap::Args, Debug)]
#[command(about = ABOUT, long_about = LONG_ABOUT, after_help = EXAMPLES)]
pub struct Args {
    /// Dataset folder (or list file)
    #[arg(value_name = "DATASET_DIR")]
    pub dataset: PathBuf,
    /// Dataset layout
    #[arg(long, value_enum, default_value = "auto")]
    pub layout: LayoutArg,
    /// Write the per-pair rows and the summary as JSON
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write the per-pair rows and the summary as CSV
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Write each pair's disparity (KITTI 16-bit PNG and colour map) and error map here
    #[arg(long, value_name = "DIR")]
    pub save_dir: Option<PathBuf>,
    /// Only pairs whose name contains this text
    #[arg(long, value_name = "TEXT")]
    pub filter: Option<String>,
    /// At most this many pairs (after --filter)
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
    #[command(flatten)]
    pub engine: super::EngineArgs,
}

/// The KITTI development kit's error colours: by the error relative to the D1 threshold,
/// min(e / 3 px, e / (5 % of gt)), in bins [lo, hi) -> RGB.
const ERROR_COLORS: [(f32, f32, [u8; 3]); 10] = [
    (0.0, 0.0625, [49, 54, 149]),
    (0.0625, 0.125, [69, 117, 180]),
    (0.125, 0.25, [116, 173, 209]),
    (0.25, 0.5, [171, 217, 233]),
    (0.5, 1.0, [224, 243, 248]),
    (1.0, 2.0, [254, 224, 144]),
    (2.0, 4.0, [253, 174, 97]),
    (4.0, 8.0, [244, 109, 67]),
    (8.0, 16.0, [215, 48, 39]),
    (16.0, f32::INFINITY, [165, 0, 38]),
];

/// An error map as RGB8: blue (far below the D1 threshold) to red (far above), black where
/// the ground truth is invalid, darkened where the pixel is occluded (`noc` false).
pub fn error_map_rgb(pred: &[f32], gt: &[f32], noc: Option<&[bool]>) -> Vec<u8> {
    let mut out = Vec::with_capacity(gt.len() * 3);
    for (i, (&p, &g)) in pred.iter().zip(gt).enumerate() {
        if !(g.is_finite() && g > 0.0) {
            out.extend_from_slice(&[0, 0, 0]);
            continue;
        }
        let p = if p.is_finite() { p } else { 0.0 };
        let e = (p - g).abs();
        let n = (e / 3.0).min(e / (0.05 * g));
        let c = ERROR_COLORS.iter().find(|(lo, hi, _)| n >= *lo && n < *hi).map_or([165, 0, 38], |b| b.2);
        let dark = noc.is_some_and(|m| !m[i]);
        out.extend(c.iter().map(|&v| if dark { v / 2 } else { v }));
    }
    out
}

const COLUMNS: [&str; 9] = ["pixels", "EPE(px)", "D1(>3px&>5%)", "bad-1(>1px)", "bad-2(>2px)", "bad-3(>3px)", "bad-4(>4px)", "RMSE(px)", ""];

fn header(name_w: usize) -> String {
    let mut s = format!("{:<name_w$} {:<4}", "pair", "set");
    s.push_str(&format!(" {:>9} {:>8} {:>13} {:>12} {:>12} {:>12} {:>12} {:>9}", COLUMNS[0], COLUMNS[1], COLUMNS[2], COLUMNS[3], COLUMNS[4], COLUMNS[5], COLUMNS[6], COLUMNS[7]));
    s
}

fn line(name: &str, set: &str, m: &Metrics, name_w: usize) -> String {
    format!(
        "{:<name_w$} {:<4} {:>9} {:>8.3} {:>12.2}% {:>11.2}% {:>11.2}% {:>11.2}% {:>11.2}% {:>9.3}",
        name, set, m.pixels, m.epe, m.d1, m.bad1, m.bad2, m.bad3, m.bad4, m.rmse
    )
}

/// The pairs to evaluate: the dataset's, filtered and limited; at least one with ground truth.
fn select_pairs(args: &Args, ds: &datasets::Dataset) -> CliResult<Vec<datasets::Pair>> {
    let mut pairs: Vec<datasets::Pair> = ds.pairs.clone();
    if let Some(f) = &args.filter {
        pairs.retain(|p| p.name.contains(f.as_str()));
    }
    if let Some(n) = args.limit {
        pairs.truncate(n);
    }
    if pairs.is_empty() {
        return Err(CliError::usage(format!(
            "{}: no pairs left to evaluate ({} found, --filter / --limit kept none)",
            args.dataset.display(),
            ds.pairs.len()
        )));
    }
    if !pairs.iter().any(|p| p.gt.is_some()) {
        return Err(CliError::usage(format!(
            "{}: none of the {} pairs has a ground-truth disparity ({} layout)",
            args.dataset.display(),
            pairs.len(),
            ds.layout
        )));
    }
    Ok(pairs)
}

/// Writes a pair's disparity (KITTI PNG and colour), its ground truth's colour and the error map.
fn save_pair(dir: &Path, name: &str, disparity: &[f32], gt: &FloatMap, noc: Option<&[bool]>) -> CliResult<()> {
    ensure_out_dir(dir)?;
    let (w, h) = (gt.width, gt.height);
    let stem = flat_name(name);
    let disp = FloatMap::new(w, h, disparity.to_vec())?;
    io::write_kitti_disparity(dir.join(format!("{stem}_disp.png")), &disp).map_err(CliError::output)?;
    io::write_disparity_color(dir.join(format!("{stem}_disp_color.png")), &disp, gt.valid_range()).map_err(CliError::output)?;
    io::write_disparity_color(dir.join(format!("{stem}_gt_color.png")), gt, gt.valid_range()).map_err(CliError::output)?;
    let err = error_map_rgb(disparity, &gt.data, noc);
    io::write_rgb8_png(dir.join(format!("{stem}_err.png")), w, h, &err).map_err(CliError::output)
}

/// What the pairs' loop gives: the metrics, the pairs skipped and the inference times.
struct Evaluated {
    acc: Accumulator,
    skipped: Vec<String>,
    times_ms: Vec<f64>,
    /// The scale each pair's answer was made at (the automatic choice's, with `--scale auto`).
    scales: Vec<f32>,
}

/// Runs the engine on every pair and scores it, printing a row per pair.
fn evaluate_pairs(args: &Args, engine: &drnet_wgpu::Engine, pairs: &[datasets::Pair], name_w: usize) -> CliResult<Evaluated> {
    let pb = progress_bar(pairs.len() as u64, "eval");
    let mut e = Evaluated { acc: Accumulator::new(), skipped: Vec::new(), times_ms: Vec::new(), scales: Vec::new() };
    for p in pairs {
        pb.set_message(p.name.clone());
        let Some(gt) = p.load_gt()? else {
            note(&pb, &format!("{}: no ground truth, skipped", p.name));
            e.skipped.push(p.name.clone());
            pb.inc(1);
            continue;
        };
        let pair = load_pair(&p.left, &p.right)?;
        let (w, h) = (pair.width(), pair.height());
        if (gt.width, gt.height) != (w, h) {
            return Err(CliError::usage(format!(
                "{}: ground truth {} is {}x{} but the images are {w}x{h}",
                p.name,
                p.gt.as_ref().map(|g| g.display().to_string()).unwrap_or_default(),
                gt.width,
                gt.height
            )));
        }
        let noc = p.load_noc_mask(w, h)?;
        let t = Instant::now();
        let out = engine.infer(&pair.left, &pair.right, &InferOptions::default())?;
        e.times_ms.push(t.elapsed().as_secs_f64() * 1e3);
        e.scales.push(out.scale);
        let row = e.acc.evaluate(p.name.clone(), &out.disparity, &gt.data, None, noc.as_deref())?.clone();
        let short: String = p.name.chars().take(name_w).collect();
        match &row.all {
            Some(m) => out_line(&pb, &line(&short, "all", m, name_w)),
            None => out_line(&pb, &format!("{short:<name_w$} all  no valid ground-truth pixel")),
        }
        if let Some(m) = &row.noc {
            out_line(&pb, &line("", "noc", m, name_w));
        }
        if let Some(dir) = &args.save_dir {
            save_pair(dir, &p.name, &out.disparity, &gt, noc.as_deref())?;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(e)
}

pub fn run(args: Args) -> CliResult<()> {
    for (p, what) in [(&args.json, "--json file"), (&args.csv, "--csv file")] {
        if let Some(p) = p {
            check_out_file(p, what)?;
        }
    }
    if let Some(d) = &args.save_dir {
        prepare_out_dir(d)?;
    }
    let ds = datasets::discover(&args.dataset, args.layout.layout())?;
    let pairs = select_pairs(&args, &ds)?;
    let with_gt = pairs.iter().filter(|p| p.gt.is_some()).count();
    // every image's header read (and its size checked) before the device and the weights
    let mut sizes = std::collections::BTreeSet::new();
    for p in pairs.iter().filter(|p| p.gt.is_some()) {
        sizes.insert(check_pair_headers(&p.left, &p.right)?);
    }
    let (weights, gpu, engine) = args.engine.load(super::ScaleArg::Auto)?;
    // and every size fits the device before any pair is decoded
    for &(w, h) in &sizes {
        engine.check_size(h, w)?;
    }
    let cfg = engine.config().clone();
    say!("dataset: {} ({} layout, {} pairs, {with_gt} with ground truth)", ds.root.display(), ds.layout, pairs.len());
    say!("adapter: {}", gpu.describe_with_driver());
    say!(
        "weights: {} (maxdisp {} from the weights' config); {}",
        weights.display(),
        cfg.maxdisp,
        super::answer_desc(&engine)
    );
    say!(
        "metrics: EPE and RMSE in px; D1 = % with error > 3 px and > 5% of gt (KITTI); bad-N = % with error > N px (N = {})",
        BAD_THRESHOLDS.map(|t| t.to_string()).join(", ")
    );
    let name_w = pairs.iter().map(|p| p.name.chars().count()).max().unwrap_or(4).clamp(8, 40);
    say!("{}", header(name_w));
    let start = Instant::now();
    let Evaluated { acc, skipped, times_ms, scales } = evaluate_pairs(&args, &engine, &pairs, name_w)?;
    let secs = start.elapsed().as_secs_f64();
    let summary = acc.summary();
    if acc.rows().is_empty() {
        return Err(CliError::usage("no pair could be evaluated"));
    }
    if summary.all.is_none() {
        return Err(CliError::usage(format!(
            "{}: no valid ground-truth pixel in any of the {} pairs evaluated (every ground-truth value is 0, \
             infinite or not a number), so there is nothing to score: check the ground-truth files and --layout",
            args.dataset.display(),
            acc.rows().len()
        )));
    }
    say!();
    say!("summary over {} pairs ({} with a non-occluded mask), pixel-weighted:", summary.pairs, summary.noc_pairs);
    say!("{}", header(name_w));
    for (set, m) in [("all", &summary.all), ("noc", &summary.noc)] {
        if let Some(m) = m {
            say!("{}", line("SUMMARY", set, m, name_w));
        }
    }
    for (set, m) in [("all", &summary.all_pair_mean), ("noc", &summary.noc_pair_mean)] {
        if let Some(m) = m {
            say!("{}", line("pair mean", set, m, name_w));
        }
    }
    if !skipped.is_empty() {
        say!("{} pair(s) without ground truth skipped", skipped.len());
    }
    let mean_ms = if times_ms.is_empty() { 0.0 } else { times_ms.iter().sum::<f64>() / times_ms.len() as f64 };
    say!("time: {secs:.1} s, {mean_ms:.1} ms inference per pair on average");
    if engine.auto_scale() {
        let mut kept: BTreeMap<String, usize> = BTreeMap::new();
        for s in &scales {
            *kept.entry(format!("{s}")).or_default() += 1;
        }
        let kept: Vec<String> = kept.iter().map(|(s, n)| format!("{s} for {n}")).collect();
        say!("automatic scale: kept {} of {} pairs", kept.join(", "), scales.len());
    }
    if let Some(path) = &args.json {
        let report = acc.report();
        let j = json!({
            "dataset": ds.root.display().to_string(),
            "layout": ds.layout.name(),
            "weights": weights.display().to_string(),
            "maxdisp": cfg.maxdisp,
            "scale": if engine.auto_scale() { json!("auto") } else { json!(engine.scale()) },
            "regression": engine.regression().to_string(),
            "subpixel": engine.subpixel(),
            "median": engine.median().map(|f| f.to_string()),
            "adapter": gpu.describe(),
            "metrics": {
                "epe": "mean |pred - gt| (px)",
                "d1": "% of pixels with error > 3 px and > 5 % of gt (KITTI)",
                "bad1": "% of pixels with error > 1 px",
                "bad2": "% of pixels with error > 2 px",
                "bad3": "% of pixels with error > 3 px",
                "bad4": "% of pixels with error > 4 px",
                "rmse": "sqrt(mean (pred - gt)^2) (px)",
            },
            "pairs": report.pairs,
            "summary": report.summary,
            "skipped": skipped,
            "seconds": secs,
            "mean_inference_ms": mean_ms,
        });
        let text = serde_json::to_string_pretty(&j).map_err(|e| CliError::failure(e.to_string()))?;
        io::write_bytes_atomic(path, text.as_bytes()).map_err(CliError::output)?;
        say!("wrote {}", path.display());
    }
    if let Some(path) = &args.csv {
        io::write_bytes_atomic(path, acc.to_csv().as_bytes()).map_err(CliError::output)?;
        say!("wrote {}", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_map_bins_invalid_and_occluded() {
        // gt 10: n = min(e / 3, e / (0.05 * 10)) = e / 3
        let gt = [10.0, 10.0, 10.0, f32::INFINITY, 10.0];
        let pred = [10.1, 13.5, 70.0, 5.0, f32::NAN];
        let m = error_map_rgb(&pred, &gt, Some(&[true, true, false, true, true]));
        assert_eq!(&m[0..3], &[49, 54, 149]); // e 0.1 -> n 0.033
        assert_eq!(&m[3..6], &[254, 224, 144]); // e 3.5 -> n 1.17
        assert_eq!(&m[6..9], &[165 / 2, 0, 38 / 2]); // e 60 -> n 20, occluded
        assert_eq!(&m[9..12], &[0, 0, 0]); // invalid gt
        assert_eq!(&m[12..15], &[253, 174, 97]); // NaN counts as 0: e 10 -> n 3.33
    }
}
