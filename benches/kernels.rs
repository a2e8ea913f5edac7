//! Per-kernel speed at the network's own shapes for a 960x540 input (padded to 960x544,
//! maxdisp 192). Prints time and GFLOP/s (2 x multiply-accumulates of the direct convolution,
//! so a Winograd row's figure is its effective rate) per kernel. Each convolution is timed with
//! the direct kernel and with every Winograd variant that computes it; `*` marks the engine's
//! pick.
//!
//! `cargo bench --bench kernels [-- FILTER] [--runs N] [--split]`; `DRNET_ADAPTER` picks the
//! adapter; `--split` also times a Winograd convolution's three kernels apart.

use std::time::Instant;

use drnet_wgpu::gpu::run;
use drnet_wgpu::gpu::Op;
use drnet_wgpu::ops::conv::choose::unsupported;
use drnet_wgpu::ops::conv::{choose, conv, ConvSpec, ConvWeights, GpuConvWeights, Role, Slabs, Variant, Winograd};
use drnet_wgpu::ops::deconv3d::{deconv3d, DeconvWeights, GpuDeconvWeights};
use drnet_wgpu::ops::{cost_conv, cost_volume, median, pool, regression, subpixel};
use drnet_wgpu::{Gpu, Shape, Tensor};

/// User + system CPU time of this process (Linux), in seconds.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // fields after the ")" that ends the command name: utime is the 12th, stime the 13th
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

struct Bench<'a> {
    gpu: &'a Gpu,
    filter: Option<String>,
    runs: usize,
    split: bool,
    slabs: std::sync::Arc<Slabs>,
}

fn seeded(n: usize, seed: u32) -> Vec<f32> {
    // xorshift: fast, deterministic, not all-zeros
    let mut s = seed.wrapping_mul(2654435761).max(1);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) * 2.0 - 1.0
        })
        .collect()
}

/// The time a bench line reports from its runs: the median, or the minimum with
/// `DRNET_BENCH_MIN=1` (steadier where other work shares the cores).
fn typical(mut times: Vec<f64>) -> f64 {
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    if std::env::var_os("DRNET_BENCH_MIN").is_some() {
        return times[0];
    }
    times[times.len() / 2]
}

impl Bench<'_> {
    fn wanted(&self, name: &str) -> bool {
        self.filter.as_ref().is_none_or(|f| name.contains(f.as_str()))
    }

    fn time(&self, name: &str, op: &Op) {
        let g = self.gpu;
        run(g, &[op]).unwrap(); // warm-up: shader compile, first touch
        let mut times = Vec::new();
        let mut cpu = Vec::new();
        for _ in 0..self.runs {
            let c = cpu_seconds();
            let t = Instant::now();
            run(g, &[op]).unwrap();
            times.push(t.elapsed().as_secs_f64());
            cpu.push(cpu_seconds().zip(c).map(|(b, a)| b - a));
        }
        let t = typical(times);
        let gflops = 2.0 * op.macs as f64 / t / 1e9;
        // on a CPU adapter, work per CPU-second of this process tells kernel changes apart
        // even when other processes share the cores
        let per_cpu = cpu.iter().flatten().copied().fold(f64::INFINITY, f64::min);
        let extra = if per_cpu.is_finite() && g.info.device_type == wgpu::DeviceType::Cpu {
            format!(" {:>8.1} GFLOP/cpu-s", 2.0 * op.macs as f64 / per_cpu / 1e9)
        } else {
            String::new()
        };
        println!("{name:<56} {:>10.1} ms {:>8.2} GMac {:>8.1} GFLOP/s{extra}", t * 1e3, op.macs as f64 / 1e9, gflops);
    }

    fn tensor(&self, s: Shape, seed: u32) -> Tensor {
        Tensor::from_data(self.gpu, s, &seeded(s.numel(), seed), "bench").unwrap()
    }

    /// Transposed conv3d k3 s2 (D/8 -> D/4).
    fn deconv(&self, name: &str, s: Shape, cout: u32) {
        if !self.wanted(name) {
            return;
        }
        let g = self.gpu;
        let dw = DeconvWeights {
            cin: s.c,
            cout,
            weight: seeded((s.c * cout * 27) as usize, 9).iter().map(|v| v * 0.05).collect(),
            bias: None,
        };
        let w = GpuDeconvWeights::new(g, &dw).unwrap();
        let x = self.tensor(s, 2);
        let y = Tensor::new(g, dw.out_shape(s), "y").unwrap();
        let op = deconv3d(g, (&x).into(), (&y).into(), &w, true, None, None).unwrap();
        self.time(name, &op);
    }

    /// A convolution with the direct kernel, then with each Winograd variant that computes it
    /// (rows named `NAME [VARIANT]`; the one the engine picks is marked with a `*`).
    fn conv(&self, name: &str, s: Shape, cout: u32, k: [u32; 3], spec: ConvSpec) {
        let g = self.gpu;
        let taps: u32 = k.iter().product();
        let cw = ConvWeights {
            cout,
            cin: s.c,
            k,
            weight: seeded((cout * s.c * taps) as usize, 7).iter().map(|v| v * 0.05).collect(),
            bias: None,
        };
        // the role the engine gives the layer (conv::Role): the refinement's rows come after
        // the disparity regression, rows 23-28 are the 128-channel feature blocks
        let role = if name.contains("refinement") {
            Role::AfterRegression
        } else if name.contains("rows 23-28") {
            Role::Features128
        } else {
            Role::BeforeRegression
        };
        let picked = choose(&cw, &spec, &self.slabs, role, Winograd::Default);
        let mut algos = vec![(None, format!("{name} [direct]{}", if picked.is_none() { "*" } else { "" }))];
        for v in Variant::ALL {
            if unsupported(&cw, &spec, v, &self.slabs).is_none() {
                algos.push((Some(v), format!("{name} [{v}]{}", if picked == Some(v) { "*" } else { "" })));
            }
        }
        for (algo, name) in algos {
            if !self.wanted(&name) {
                continue;
            }
            let w = match algo {
                Some(v) => GpuConvWeights::winograd(g, &cw, &spec, v, &self.slabs).unwrap(),
                None => GpuConvWeights::new(g, &cw).unwrap(),
            };
            let x = self.tensor(s, 1);
            let so = spec.out_shape(s, cout, k).unwrap();
            let y = Tensor::new(g, so, "y").unwrap();
            let op = conv(g, (&x).into(), (&y).into(), &w, &spec, None, None).unwrap();
            self.time(&name, &op);
            if algo.is_some() && self.split {
                self.split_stages(op);
            }
        }
    }

    /// A Winograd convolution's three kernels timed apart (`--split`): input transform, GEMM,
    /// output transform.
    fn split_stages(&self, op: Op) {
        self.time_parts(op, &["in", "gemm", "out"], |label| if label.contains(":in_") { 0 } else if label.contains(":gemm") { 1 } else { 2 });
    }

    /// The dispatches of `op` timed in groups: `part(pipeline label)` is the index in `names`.
    fn time_parts(&self, op: Op, names: &[&str], part: impl Fn(&str) -> usize) {
        let Op { dispatches, owned, .. } = op;
        let mut parts: Vec<(&str, Vec<drnet_wgpu::gpu::kernel::Dispatch>)> = names.iter().map(|&n| (n, Vec::new())).collect();
        for d in dispatches {
            parts[part(&d.pipeline.label)].1.push(d);
        }
        for (stage, dispatches) in parts {
            let n = dispatches.len();
            let part = Op { name: stage.into(), kind: "conv", dispatches, macs: 0, owned: Vec::new() };
            self.time_rate(&format!("    {stage} ({n} dispatches)"), &part, 0.0, "");
        }
        drop(owned);
    }

    /// Typical wall time of `op` over `runs` runs after a warm-up run (see [`typical`]).
    fn median(&self, op: &Op) -> f64 {
        let g = self.gpu;
        run(g, &[op]).unwrap();
        let times: Vec<f64> = (0..self.runs)
            .map(|_| {
                let t = Instant::now();
                run(g, &[op]).unwrap();
                t.elapsed().as_secs_f64()
            })
            .collect();
        typical(times)
    }

    /// For kernels where MACs make no sense: time and a rate of `amount` `unit`s per second.
    fn time_rate(&self, name: &str, op: &Op, amount: f64, unit: &str) {
        let t = self.median(op);
        println!("{name:<56} {:>10.1} ms {:>8.2} {unit}", t * 1e3, amount / t / 1e9);
    }

    /// Cost volume of two C-channel h x w maps with `planes` planes; rate: GB/s of texels
    /// moved (each output texel written once, and one shifted feature texel read for it).
    fn cost_volume(&self, name: &str, f: Shape, planes: u32) {
        if !self.wanted(name) {
            return;
        }
        let (l, r) = (self.tensor(f, 1), self.tensor(f, 2));
        let so = cost_volume::out_shape(f, planes);
        let y = Tensor::new(self.gpu, so, "cost").unwrap();
        let op = cost_volume::cost_volume(self.gpu, (&l).into(), (&r).into(), (&y).into()).unwrap();
        self.time_rate(name, &op, 2.0 * so.bytes() as f64, "GB/s");
    }

    /// Rows 36-37 fused (`ops::cost_conv`) on two C-channel h x w maps, `planes` planes, 32
    /// outputs; `--split` times its derived convolutions (Winograd, direct) and its combining
    /// kernel apart.
    fn cost_conv(&self, name: &str, f: Shape, planes: u32) {
        if !self.wanted(name) {
            return;
        }
        let g = self.gpu;
        let cw = ConvWeights { cout: 32, cin: 2 * f.c, k: [3; 3], weight: seeded((64 * f.c * 27) as usize, 7).iter().map(|v| v * 0.05).collect(), bias: Some(vec![0.1; 32]) };
        let w = cost_conv::GpuCostConvWeights::new(g, &cw, true, Winograd::Default, &self.slabs).unwrap();
        let (l, r) = (self.tensor(f, 1), self.tensor(f, 2));
        let y = Tensor::new(g, cost_conv::out_shape(&w, f, planes), "y").unwrap();
        let op = cost_conv::cost_conv(g, (&l).into(), (&r).into(), (&y).into(), &w, &[]).unwrap();
        self.time(name, &op);
        if self.split {
            let names = ["3x3 (winograd)", "3x5 and 3x1 (direct)", "combine"];
            self.time_parts(op, &names, |label| {
                if label.contains("cost_conv") {
                    2
                } else if label.contains("winograd") || label.contains(":gemm") {
                    0
                } else {
                    1
                }
            });
        }
    }

    /// Regression of a C x P x h x w cost to maxdisp x H x W; rate: G samples/s of the
    /// (never stored) upsampled volume.
    fn regression(&self, name: &str, cost: Shape, maxdisp: u32, h: u32, w: u32, how: regression::Regression) {
        if !self.wanted(name) {
            return;
        }
        let c = self.tensor(cost, 3);
        let y = Tensor::new(self.gpu, Shape::map(cost.c, h, w), "disp").unwrap();
        let op = regression::regression(self.gpu, (&c).into(), (&y).into(), maxdisp, how).unwrap();
        self.time_rate(name, &op, cost.c as f64 * maxdisp as f64 * h as f64 * w as f64, "Gsample/s");
    }

    /// Weighted median of a 1-channel h x w disparity guided by a 3-channel image (padded
    /// maps of `s`); rate: G samples/s gathered (each sample is then visited by every
    /// bisection step).
    fn weighted_median(&self, name: &str, s: Shape, h: u32, w: u32, radius: u32) {
        if !self.wanted(name) {
            return;
        }
        let f = median::MedianFilter::new(radius).unwrap();
        // a disparity in 0..64 px, so the bisection runs its usual number of steps
        let d: Vec<f32> = seeded((s.h * s.w) as usize, 5).iter().map(|v| 32.0 + 32.0 * v).collect();
        let dt = Tensor::new(self.gpu, Shape::map(1, s.h, s.w), "disp").unwrap();
        dt.write(self.gpu, &d).unwrap();
        let guide = self.tensor(Shape::map(3, s.h, s.w), 6);
        let out = Tensor::new(self.gpu, Shape::map(1, s.h, s.w), "filtered").unwrap();
        let op = median::weighted_median(self.gpu, (&dt).into(), (&guide).into(), drnet_wgpu::ops::image::IMAGENET_STD, &out, h, w, f).unwrap();
        let side = (2 * f.n() + 1) as f64;
        self.time_rate(name, &op, side * side * h as f64 * w as f64, "Gsample/s");
    }

    /// Sub-pixel refinement of a 1-channel h x w disparity from two 3-channel images (padded
    /// maps of `s`); rate: G window pixels/s matched (each at three disparities).
    fn subpixel(&self, name: &str, s: Shape, h: u32, w: u32) {
        if !self.wanted(name) {
            return;
        }
        // a disparity in 8..56 px, so nearly every window is inside the right image
        let d: Vec<f32> = seeded((s.h * s.w) as usize, 5).iter().map(|v| 32.0 + 24.0 * v).collect();
        let dt = Tensor::new(self.gpu, Shape::map(1, s.h, s.w), "disp").unwrap();
        dt.write(self.gpu, &d).unwrap();
        let (l, r) = (self.tensor(Shape::map(3, s.h, s.w), 6), self.tensor(Shape::map(3, s.h, s.w), 8));
        let out = Tensor::new(self.gpu, Shape::map(1, s.h, s.w), "refined").unwrap();
        let op = subpixel::refine(self.gpu, drnet_wgpu::gpu::Chans::channel(&dt, 0).unwrap(), (&l).into(), (&r).into(),
            drnet_wgpu::ops::image::IMAGENET_STD, &out, h, w).unwrap();
        let side = (2 * subpixel::RADIUS + 1) as f64;
        self.time_rate(name, &op, side * side * h as f64 * w as f64, "Gpixel/s");
    }

    /// k x k average pool; rate: GB/s of texels moved (input, scratch written and read, output).
    fn avg_pool(&self, name: &str, s: Shape, k: u32) {
        if !self.wanted(name) {
            return;
        }
        let x = self.tensor(s, 4);
        let y = Tensor::new(self.gpu, s, "pooled").unwrap();
        let op = pool::avg_pool(self.gpu, (&x).into(), (&y).into(), k, None).unwrap();
        self.time_rate(name, &op, 4.0 * s.bytes() as f64, "GB/s");
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let mut filter = None;
    let mut runs = 3;
    let mut split = false;
    let mut i = 0;
    while i < args.len() {
        if args[i] == "--split" {
            split = true;
        } else if args[i] == "--runs" {
            runs = args[i + 1].parse().expect("--runs N");
            i += 1;
        } else {
            filter = Some(args[i].clone());
        }
        i += 1;
    }
    let gpu = Gpu::from_env().unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    });
    println!("adapter: {}", gpu.describe());
    let slabs = std::sync::Arc::new(Slabs::new(&gpu).unwrap());
    let b = Bench { gpu: &gpu, filter, runs, split, slabs };
    let (d4, h4, w4) = (48, 136, 240);
    let (d8, h8, w8) = (24, 68, 120);
    let k3 = [3, 3, 3];
    b.conv("conv3d 64->32 48x136x240", Shape::new(64, d4, h4, w4), 32, k3, ConvSpec::d3(3, 1, 1, true));
    b.conv("conv3d 32->32 48x136x240", Shape::new(32, d4, h4, w4), 32, k3, ConvSpec::d3(3, 1, 1, true));
    for d in [1, 2, 4] {
        b.conv(&format!("conv3d 32->32 24x68x120 dil {d}"), Shape::new(32, d8, h8, w8), 32, k3, ConvSpec::d3(3, 1, d, true));
    }
    b.conv("conv3d 32->32 s2 48x136x240->24x68x120", Shape::new(32, d4, h4, w4), 32, k3, ConvSpec::d3(3, 2, 1, true));
    b.conv("conv3d 96->32 24x68x120", Shape::new(96, d8, h8, w8), 32, k3, ConvSpec::d3(3, 1, 1, true));
    b.deconv("deconv3d 32->32 24x68x120->48x136x240", Shape::new(32, d8, h8, w8), 32);
    b.conv("conv3d head 32->2 48x136x240", Shape::new(32, d4, h4, w4), 2, k3, ConvSpec::d3(3, 1, 1, false));
    b.conv("conv2d 32->32 272x480", Shape::map(32, 2 * h4, 2 * w4), 32, [1, 3, 3], ConvSpec::d2(3, 1, 1, true));
    b.conv("conv2d 64->64 136x240", Shape::map(64, h4, w4), 64, [1, 3, 3], ConvSpec::d2(3, 1, 1, true));
    b.conv("conv2d 128->128 136x240 (rows 23-28)", Shape::map(128, h4, w4), 128, [1, 3, 3], ConvSpec::d2(3, 1, 1, true));
    b.conv("conv2d 128->128 136x240 dil 2 (rows 23-28)", Shape::map(128, h4, w4), 128, [1, 3, 3], ConvSpec::d2(3, 1, 2, true));
    b.conv("conv2d 128->128 136x240 dil 15", Shape::map(128, h4, w4), 128, [1, 3, 3], ConvSpec::d2(3, 1, 15, true));
    b.conv("conv2d 704->128 136x240", Shape::map(704, h4, w4), 128, [1, 3, 3], ConvSpec::d2(3, 1, 1, true));
    b.conv("conv2d 32->32 544x960 (refinement)", Shape::map(32, 544, 960), 32, [1, 3, 3], ConvSpec::d2(3, 1, 1, true));
    b.conv("conv2d 32->2 544x960 (refinement row 14)", Shape::map(32, 544, 960), 2, [1, 3, 3], ConvSpec::d2(3, 1, 1, false));
    b.cost_volume("cost volume 32ch 136x240 -> 64x48x136x240", Shape::map(32, h4, w4), d4);
    b.cost_conv("cost volume + conv3d 64->32 fused, 32ch 136x240 -> 32x48x136x240", Shape::map(32, h4, w4), d4);
    let pad = |kw: u32| ConvSpec { stride: [1; 3], pad: [0, 1, kw / 2], dilation: [1; 3], relu: false };
    b.conv("conv2d 32->576 k1x3x1 136x240 (fused row 37's tap maps)", Shape::map(32, h4, w4), 576, [1, 3, 1], pad(1));
    b.conv("conv2d 32->32 k1x3x5 136x240 (fused row 37's Q, S)", Shape::map(32, h4, w4), 32, [1, 3, 5], pad(5));
    let cost = Shape::new(2, d4, h4, w4);
    b.regression("regression 2x48x136x240 -> 192x544x960", cost, 4 * d4, 4 * h4, 4 * w4, regression::Regression::SoftArgmax);
    let window = regression::Regression::ModeWindow { radius: 4 };
    b.regression("regression, mode window +-4", cost, 4 * d4, 4 * h4, 4 * w4, window);
    b.avg_pool("avg pool 15x15 128x136x240", Shape::map(128, h4, w4), 15);
    b.weighted_median("weighted median r10 (11x11 samples) 540x960", Shape::map(1, 544, 960), 540, 960, 10);
    b.subpixel("sub-pixel refinement (9x9 ZNCC) 540x960", Shape::map(1, 544, 960), 540, 960);
}
