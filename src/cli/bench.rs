//! `drnet-wgpu bench`: the network's speed per stage (or per layer) on one adapter.

use std::path::PathBuf;
use std::time::Instant;

use drnet_wgpu::model::profile::{run_once, stage_units, units, Timestamps, Unit};
use drnet_wgpu::model::{Config, WeightFile};
use drnet_wgpu::ops::image::{IMAGENET_MEAN, IMAGENET_STD};
use drnet_wgpu::reference::image::normalize_pad;
use drnet_wgpu::{io, Engine, Gpu};
use serde_json::json;

use super::{check_out_file, median, mib, note, progress_bar, resolve_weights, spinner, CliError, CliResult};

const ABOUT: &str = "Time the network per stage (or per layer): ms, GMac, GFLOP/s, share; FPS and memory";

const LONG_ABOUT: &str = "\
Times StereoDRNet on one adapter: warm-up runs, then N timed runs on seeded random images.
Without --weights the default architecture (maxdisp 192, the paper's block counts, with
refinement unless --unrefined) runs with seeded random weights of the right shapes, so the
architecture's speed can be measured without a trained file.

Each stage (or, with --per-layer, each layer) runs in its own compute pass. Its time comes from
GPU timestamps written at the pass's begin and end when the adapter has them, else from the
wall clock around submitting it alone and waiting. The table gives each row's median over the runs
and its share of the sum of those medians; the total is the median of the runs' totals.
GFLOP/s counts 2 FLOP per multiply-accumulate of useful work. With --per-layer each row's
kind names a convolution's algorithm: its Winograd tile (conv F(4x4), conv F(2x4x4), ...) or
plain conv for the direct kernel. Peak device memory is the planned
activations plus the weights (plus the post-processing's maps with --subpixel / --median).

With --scale S the network runs at the input size times S, as `infer --scale S` runs it.
With --subpixel and/or --median, the post-processing that `infer` applies with them runs after
the network as one more stage, post-processing (one row per filter and one for the crop that
makes the answer, with --per-layer), and counts in the total and the FPS.

On a CPU adapter (lavapipe) a 960x540 run of the full model takes on the order of a minute.";

const EXAMPLES: &str = "\
Examples:
  drnet-wgpu bench
  drnet-wgpu bench --unrefined --runs 5
  drnet-wgpu bench --width 640 --height 480 --per-layer --json bench.json
  drnet-wgpu bench --weights weights/drnet-default.safetensors --mode-window 4 --subpixel --median 10
  drnet-wgpu bench --weights weights/drnet-default.safetensors --adapter nvidia";

#[derive(clap::Args, Debug)]
#[command(about = ABOUT, long_about = LONG_ABOUT, after_help = EXAMPLES)]
pub struct Args {
    /// Input width in pixels
    #[arg(long, default_value_t = 960)]
    pub width: u32,
    /// Input height in pixels
    #[arg(long, default_value_t = 540)]
    pub height: u32,
    /// The model without the refinement network
    #[arg(long)]
    pub unrefined: bool,
    /// Maximum disparity of the random-weight model (a multiple of 8)
    #[arg(long, value_name = "N", default_value_t = 192, conflicts_with = "weights")]
    pub maxdisp: u32,
    /// Time this weight file's model instead of the default architecture with random weights
    #[arg(long, value_name = "FILE", conflicts_with = "unrefined")]
    pub weights: Option<PathBuf>,
    /// Seed of the random weights and input images
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Timed runs (the table shows their median)
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub runs: u32,
    /// Untimed runs first (shader compilation, caches)
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub warmup: u32,
    /// Time every layer (one compute pass per layer) and print a per-layer table too
    #[arg(long)]
    pub per_layer: bool,
    /// Use the wall clock even when the adapter has GPU timestamps
    #[arg(long)]
    pub wall_clock: bool,
    /// Write the results as JSON
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub device: super::DeviceArgs,
    #[command(flatten)]
    pub answer: super::AnswerArgs,
}

/// Seeded RGB noise in [0, 1], H x W x 3.
fn random_image(w: u32, h: u32, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..(w * h * 3) as usize)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect()
}

/// A row of a results table.
#[derive(Clone, Debug)]
struct Row {
    stage: &'static str,
    name: String,
    kind: &'static str,
    ms: f64,
    macs: u64,
}

fn gflops(macs: u64, ms: f64) -> f64 {
    if ms > 0.0 {
        2.0 * macs as f64 / (ms * 1e-3) / 1e9
    } else {
        0.0
    }
}

fn row_json(r: &Row, total_ms: f64) -> serde_json::Value {
    json!({
        "stage": r.stage,
        "name": r.name,
        "kind": r.kind,
        "ms": r.ms,
        "gmac": r.macs as f64 / 1e9,
        "gflops": gflops(r.macs, r.ms),
        "share": if total_ms > 0.0 { r.ms / total_ms } else { 0.0 },
    })
}

/// Prints the rows and a sum line; `total_ms` (the sum of the rows' medians) is what the
/// shares are of, so that they add up to 100 %.
fn print_table(title: &str, rows: &[Row], total_ms: f64, with_kind: bool) {
    let width = rows.iter().map(|r| r.name.chars().count()).max().unwrap_or(5).clamp(5, 60);
    let kind = if with_kind { format!(" {:<13}", "kind") } else { String::new() };
    say!("{:<width$}{kind} {:>11} {:>9} {:>9} {:>7}", title, "time ms", "GMac", "GFLOP/s", "share");
    for r in rows {
        let name: String = r.name.chars().take(width).collect();
        let kind = if with_kind { format!(" {:<13}", r.kind) } else { String::new() };
        say!(
            "{:<width$}{kind} {:>11.2} {:>9.3} {:>9.2} {:>6.1}%",
            name,
            r.ms,
            r.macs as f64 / 1e9,
            gflops(r.macs, r.ms),
            if total_ms > 0.0 { 100.0 * r.ms / total_ms } else { 0.0 }
        );
    }
    let macs: u64 = rows.iter().map(|r| r.macs).sum();
    let kind = if with_kind { format!(" {:<12}", "") } else { String::new() };
    say!("{:<width$}{kind} {:>11.2} {:>9.3} {:>9.2} {:>6.1}%", "sum", total_ms, macs as f64 / 1e9, gflops(macs, total_ms), 100.0);
}

/// The model to time: the weight file's, or the default architecture with seeded weights.
fn model(args: &Args) -> CliResult<(WeightFile, String)> {
    Ok(match &args.weights {
        Some(p) => {
            let p = resolve_weights(Some(p))?;
            (WeightFile::open(&p)?, p.display().to_string())
        }
        None => {
            let cfg = Config { refinement: !args.unrefined, maxdisp: args.maxdisp, ..Config::default() };
            (WeightFile::random(cfg, args.seed)?, format!("seeded random weights (seed {})", args.seed))
        }
    })
}

/// The timed runs' figures: per unit, the ms of each run; the runs' totals and wall clocks.
struct Timings {
    per_unit: Vec<Vec<f64>>,
    totals: Vec<f64>,
    walls: Vec<f64>,
}

/// Runs the units `warmup + runs` times, with progress, keeping the timed runs' figures.
fn time_runs(gpu: &Gpu, units: &[Unit], ts: Option<&Timestamps>, warmup: u32, runs: u32) -> drnet_wgpu::Result<Timings> {
    let pb = progress_bar((warmup + runs) as u64, "bench");
    let mut t = Timings { per_unit: vec![Vec::new(); units.len()], totals: Vec::new(), walls: Vec::new() };
    for r in 0..warmup + runs {
        let warm = r < warmup;
        pb.set_message(if warm { "warm-up" } else { "timed run" });
        let (ms, wall) = run_once(gpu, units, ts)?;
        let total: f64 = ms.iter().sum();
        let label = if warm { format!("warm-up {}/{warmup}", r + 1) } else { format!("run {}/{runs}", r + 1 - warmup) };
        note(&pb, &format!("{label}: {total:.1} ms (wall {wall:.1} ms)"));
        if !warm {
            for (v, m) in t.per_unit.iter_mut().zip(&ms) {
                v.push(*m);
            }
            t.totals.push(total);
            t.walls.push(wall);
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(t)
}

/// One row per stage name (a stage can occur more than once, e.g. the two views' features),
/// its time the median over runs of the run's sum for that stage.
fn stage_rows(units: &[Unit], t: &Timings) -> Vec<Row> {
    let mut rows: Vec<Row> = Vec::new();
    let mut runs: Vec<Vec<f64>> = Vec::new();
    for (u, ms) in units.iter().zip(&t.per_unit) {
        let idx = match rows.iter().position(|r| r.stage == u.stage) {
            Some(i) => i,
            None => {
                rows.push(Row { stage: u.stage, name: u.stage.to_string(), kind: "stage", ms: 0.0, macs: 0 });
                runs.push(vec![0.0; t.totals.len()]);
                rows.len() - 1
            }
        };
        rows[idx].macs += u.macs;
        for (acc, m) in runs[idx].iter_mut().zip(ms) {
            *acc += m;
        }
    }
    for (r, runs) in rows.iter_mut().zip(&runs) {
        r.ms = median(runs);
    }
    rows
}

/// How the units are timed: GPU timestamps when the adapter has them (and enough queries),
/// else the wall clock; the JSON name and the sentence for the header.
fn timing_method(gpu: &Gpu, units: usize, wall_clock: bool) -> (Option<Timestamps>, &'static str, &'static str) {
    let can_ts = gpu.features.timestamps && 2 * units as u32 <= wgpu::QUERY_SET_MAX_QUERIES;
    let ts = (can_ts && !wall_clock).then(|| Timestamps::new(gpu, units));
    let how = if ts.is_some() {
        "GPU timestamps at each compute pass's begin and end"
    } else if gpu.features.timestamps && !wall_clock {
        "wall clock, each pass submitted alone (too many passes for one timestamp query set)"
    } else {
        "wall clock, each pass submitted alone and waited for"
    };
    let name = if ts.is_some() { "gpu-timestamps" } else { "wall-clock" };
    (ts, name, how)
}

pub fn run(args: Args) -> CliResult<()> {
    if args.width == 0 || args.height == 0 {
        return Err(CliError::usage("--width and --height must be positive"));
    }
    if args.runs == 0 {
        return Err(CliError::usage("--runs must be at least 1"));
    }
    if let Some(j) = &args.json {
        check_out_file(j, "--json file")?;
    }
    let (file, weights_desc) = model(&args)?;
    let gpu = args.device.open()?;
    let sp = spinner("loading weights");
    super::one_scale(&args.answer, "bench")?;
    let engine = args.answer.apply(Engine::new(gpu.clone(), &file)?, super::ScaleArg::Fixed(1.0))?;
    let cfg = engine.config().clone();
    let (w, h) = (args.width, args.height);
    // the network's size (the input's, or resized by --scale), and a check that the run fits
    // the device's memory and limits before anything is allocated
    let ((fh, fw), (hp, wp)) = engine.sizes(h, w)?;
    engine.check_size(h, w)?;
    let model_desc = if cfg.refinement { "full model with refinement" } else { "model without refinement" };
    say!(
        "drnet-wgpu bench: {w}x{h} (network at {wp}x{hp}), maxdisp {}, {model_desc}, {weights_desc}, {}",
        cfg.maxdisp,
        super::answer_desc(&engine)
    );
    say!("adapter: {}", gpu.describe_with_driver());
    sp.set_message(format!("building the graph for {wp}x{hp} (memory plan, pipelines)"));
    let t = Instant::now();
    let result = engine.with_graph_and_post(h, w, engine.graph_options(), |g, post_ops, post_bytes| {
        let build_ms = t.elapsed().as_secs_f64() * 1e3;
        sp.finish_and_clear();
        let (tl, tr) = g.inputs();
        let input = |seed| normalize_pad(&random_image(fw, fh, seed), fh, fw, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
        tl.write(&gpu, &input(args.seed))?;
        tr.write(&gpu, &input(args.seed + 1))?;
        let mut units = units(g, args.per_layer);
        if !post_ops.is_empty() {
            units.extend(stage_units("post-processing", post_ops, args.per_layer));
        }
        let (ts, timing, how) = timing_method(&gpu, units.len(), args.wall_clock);
        say!(
            "timing: {how}; {} warm-up + {} timed run(s), {} pass(es) per run; graph built in {build_ms:.0} ms",
            args.warmup,
            args.runs,
            units.len()
        );
        let runs = time_runs(&gpu, &units, ts.as_ref(), args.warmup, args.runs)?;
        let layer_rows: Vec<Row> = units
            .iter()
            .zip(&runs.per_unit)
            .map(|(u, t)| Row { stage: u.stage, name: u.name.clone(), kind: u.kind, ms: median(t), macs: u.macs })
            .collect();
        let stage_rows = stage_rows(&units, &runs);
        let total_ms = median(&runs.totals);
        // shares are of the sum of the rows' medians (close to, not always equal to, the
        // median of the runs' totals)
        let stage_sum: f64 = stage_rows.iter().map(|r| r.ms).sum();
        let layer_sum: f64 = layer_rows.iter().map(|r| r.ms).sum();
        let wall_ms = median(&runs.walls);
        let macs = g.macs();
        let act = g.activation_bytes();
        let wb = engine.weight_bytes();
        say!();
        print_table("stage", &stage_rows, stage_sum, false);
        if args.per_layer {
            say!();
            print_table("layer", &layer_rows, layer_sum, true);
        }
        say!();
        say!(
            "total: {total_ms:.1} ms median over {} run(s) ({}), {:.3} FPS; wall clock {wall_ms:.1} ms",
            args.runs,
            timing.replace('-', " "),
            if total_ms > 0.0 { 1e3 / total_ms } else { 0.0 }
        );
        say!("work: {:.2} GMac ({:.1} GFLOP/s)", macs as f64 / 1e9, gflops(macs, total_ms));
        let post_mem = if post_bytes > 0 { format!(" + post-processing {}", mib(post_bytes)) } else { String::new() };
        say!("peak device memory: {} (activations {} + weights {}{post_mem})", mib(act + wb + post_bytes), mib(act), mib(wb));
        say!("adapter: {}", gpu.describe_with_driver());
        let j = json!({
            "adapter": gpu.info.name,
            "adapter_description": gpu.describe(),
            "backend": format!("{:?}", gpu.info.backend),
            "device_type": format!("{:?}", gpu.info.device_type),
            "driver": format!("{} {}", gpu.info.driver, gpu.info.driver_info).trim().to_string(),
            "width": w,
            "height": h,
            "padded_width": wp,
            "padded_height": hp,
            "maxdisp": cfg.maxdisp,
            "refinement": cfg.refinement,
            "scale": engine.scale(),
            "regression": engine.regression().to_string(),
            "subpixel": engine.subpixel(),
            "median": engine.median().map(|f| f.to_string()),
            "config": serde_json::to_value(&cfg).unwrap_or_default(),
            "weights": weights_desc,
            "warmup": args.warmup,
            "runs": args.runs,
            "timing": timing,
            "per_layer": args.per_layer,
            "stages": stage_rows.iter().map(|r| row_json(r, stage_sum)).collect::<Vec<_>>(),
            "layers": if args.per_layer {
                serde_json::Value::Array(layer_rows.iter().map(|r| row_json(r, layer_sum)).collect())
            } else {
                serde_json::Value::Null
            },
            "run_ms": runs.totals,
            "run_wall_ms": runs.walls,
            "total_ms": total_ms,
            "wall_ms": wall_ms,
            "fps": if total_ms > 0.0 { 1e3 / total_ms } else { 0.0 },
            "total_gmac": macs as f64 / 1e9,
            "gflops": gflops(macs, total_ms),
            "activation_bytes": act,
            "weight_bytes": wb,
            "post_bytes": post_bytes,
            "peak_memory_bytes": act + wb + post_bytes,
            "graph_build_ms": build_ms,
        });
        Ok(j)
    });
    sp.finish_and_clear();
    let j = result?;
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&j).map_err(|e| CliError::failure(e.to_string()))?;
        io::write_bytes_atomic(path, text.as_bytes()).map_err(CliError::output)?;
        say!("wrote {}", path.display());
    }
    Ok(())
}
