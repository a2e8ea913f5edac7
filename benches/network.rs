//! The whole network at 960x540 (padded to 960x544), maxdisp 192, default architecture,
//! seeded weights of the real shapes: per-stage time, GMac, GFLOP/s and peak memory.
//!
//! `cargo bench --bench network [-- --unrefined] [--width W --height H] [--runs N]`
//! (`drnet-wgpu bench` prints the same with more options: per-layer times, JSON.)

use std::sync::Arc;

use drnet_wgpu::model::profile::{run_once, units, Timestamps};
use drnet_wgpu::model::{Config, GraphOptions, WeightFile};
use drnet_wgpu::ops::image::{IMAGENET_MEAN, IMAGENET_STD};
use drnet_wgpu::reference::image::normalize_pad;
use drnet_wgpu::{Engine, Gpu};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let arg = |name: &str, default: u32| -> u32 {
        args.iter().position(|a| a == name).map_or(default, |i| args[i + 1].parse().expect(name))
    };
    let (w, h, runs) = (arg("--width", 960), arg("--height", 540), arg("--runs", 1) as usize);
    let cfg = Config { refinement: !args.iter().any(|a| a == "--unrefined"), ..Config::default() };
    let gpu = Arc::new(Gpu::from_env().unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    }));
    println!("adapter: {}", gpu.describe());
    let engine = Engine::new(gpu.clone(), &WeightFile::random(cfg.clone(), 1).unwrap()).unwrap();
    let (hp, wp) = cfg.padded(h, w);
    engine
        .with_graph(h, w, GraphOptions::default(), |g| {
            println!(
                "{w}x{h} (padded {wp}x{hp}), maxdisp {}, refinement {}: activations {:.0} MB, weights {:.1} MB",
                cfg.maxdisp,
                cfg.refinement,
                g.activation_bytes() as f64 / 1e6,
                engine.weight_bytes() as f64 / 1e6
            );
            // seeded, textured inputs: a gradient with noise, the right view shifted
            let img: Vec<f32> = (0..(w * h * 3)).map(|i| ((i % 251) as f32 / 251.0 + (i / (3 * w)) as f32 / h as f32) * 0.5).collect();
            let (tl, tr) = g.inputs();
            tl.write(&gpu, &normalize_pad(&img, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD))?;
            tr.write(&gpu, &normalize_pad(&img[3 * 8..].iter().chain(&img[..3 * 8]).copied().collect::<Vec<_>>(), h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD))?;
            let units = units(g, false);
            let ts = gpu.features.timestamps.then(|| Timestamps::new(&gpu, units.len()));
            run_once(&gpu, &units, ts.as_ref())?; // warm-up: shader compiles
            let mut all: Vec<Vec<f64>> = Vec::new();
            for _ in 0..runs {
                all.push(run_once(&gpu, &units, ts.as_ref())?.0);
            }
            let med = |mut v: Vec<f64>| {
                v.sort_by(|a, b| a.partial_cmp(b).unwrap());
                v[v.len() / 2]
            };
            let ms: Vec<f64> = (0..units.len()).map(|i| med(all.iter().map(|r| r[i]).collect())).collect();
            let total: f64 = ms.iter().sum();
            println!("{:<28} {:>10} {:>9} {:>9} {:>6}", "stage", "ms", "GMac", "GFLOP/s", "share");
            for (u, t) in units.iter().zip(&ms) {
                let gf = 2.0 * u.macs as f64 / (t * 1e-3) / 1e9;
                println!("{:<28} {:>10.1} {:>9.2} {:>9.1} {:>5.1}%", u.name, t, u.macs as f64 / 1e9, gf, 100.0 * t / total);
            }
            println!("total {total:.1} ms ({:.3} FPS), {:.1} GMac, {:.1} GFLOP/s", 1e3 / total, g.macs() as f64 / 1e9, 2.0 * g.macs() as f64 / (total * 1e-3) / 1e9);
            println!("peak device memory {:.0} MB", (g.activation_bytes() + engine.weight_bytes()) as f64 / 1e6);
            Ok(())
        })
        .unwrap();
}
