//! The whole network at 960x540 (padded to 960x544), maxdisp 192, default architecture,
//! seeded weights of the real shapes: per-stage time, GMac, GFLOP/s and peak memory.
//!
//! `cargo bench --bench network [-- --unrefined] [--width W --height H] [--runs N]`
//! (`drnet-wgpu bench` prints the same with more options.)

use std::sync::Arc;

use drnet_wgpu::model::{Config, GraphOptions, WeightFile};
use drnet_wgpu::{Engine, Gpu};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let arg = |name: &str, default: u32| -> u32 {
        args.iter().position(|a| a == name).map_or(default, |i| args[i + 1].parse().expect(name))
    };
    let (w, h, runs) = (arg("--width", 960), arg("--height", 540), arg("--runs", 1));
    let cfg = Config { refinement: !args.iter().any(|a| a == "--unrefined"), ..Config::default() };
    let gpu = Arc::new(Gpu::from_env().unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    }));
    println!("adapter: {}", gpu.describe());
    let engine = Engine::new(gpu.clone(), &WeightFile::random(cfg.clone(), 1).unwrap()).unwrap();
    let (hp, wp) = cfg.padded(h, w);
    engine
        .with_graph(hp, wp, GraphOptions::default(), |g| {
            println!(
                "{w}x{h} (padded {wp}x{hp}), maxdisp {}, refinement {}: activations {:.0} MB, weights {:.1} MB",
                cfg.maxdisp,
                cfg.refinement,
                g.activation_bytes() as f64 / 1e6,
                engine.weight_bytes() as f64 / 1e6
            );
            g.run_timed(&gpu)?; // warm-up: shader compiles
            let mut totals = Vec::new();
            for run in 0..runs {
                let stages = g.run_timed(&gpu)?;
                let total: f64 = stages.iter().map(|s| s.seconds).sum();
                totals.push(total);
                if run + 1 == runs {
                    println!("{:<28} {:>10} {:>9} {:>9} {:>6}", "stage", "ms", "GMac", "GFLOP/s", "share");
                    for s in &stages {
                        println!(
                            "{:<28} {:>10.1} {:>9.2} {:>9.1} {:>5.1}%",
                            s.name,
                            s.seconds * 1e3,
                            s.macs as f64 / 1e9,
                            2.0 * s.macs as f64 / s.seconds / 1e9,
                            100.0 * s.seconds / total
                        );
                    }
                }
            }
            totals.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let t = totals[totals.len() / 2];
            println!("total {:.1} ms ({:.3} FPS), {:.1} GMac", t * 1e3, 1.0 / t, g.macs() as f64 / 1e9);
            println!("peak device memory {:.0} MB", (g.activation_bytes() + engine.weight_bytes()) as f64 / 1e6);
            Ok(())
        })
        .unwrap();
}
