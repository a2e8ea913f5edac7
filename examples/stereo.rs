//! Embedding the engine: disparity and depth of a stereo pair in a dozen lines.
//!
//! `cargo run --release --example stereo -- WEIGHTS LEFT RIGHT [FOCAL_PX BASELINE_M]`
//! writes `disparity.pfm` (and `depth.pfm` with a focal length and baseline).

use std::path::Path;
use std::sync::Arc;

use drnet_wgpu::io::{load_rgb, write_depth_pfm, write_pfm_map, FloatMap};
use drnet_wgpu::{Engine, Gpu, GpuOptions, InferOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        eprintln!("usage: stereo WEIGHTS LEFT RIGHT [FOCAL_PX BASELINE_M]");
        std::process::exit(2);
    }
    // the best adapter (or DRNET_ADAPTER=cpu|vulkan|<name>); an app may instead hand its own
    // wgpu device and queue to Gpu::from_device
    let gpu = Arc::new(Gpu::new(&GpuOptions { adapter: drnet_wgpu::AdapterChoice::from_env(), ..Default::default() })?);
    let engine = Engine::from_file(gpu.clone(), Path::new(&args[0]))?;
    let left = load_rgb(&args[1])?;
    let right = load_rgb(&args[2])?;
    let t = std::time::Instant::now();
    let out = engine.infer(&left, &right, &InferOptions::default())?;
    println!("{} on {}: {}x{} in {:.2} s", args[1], gpu.describe(), out.width, out.height, t.elapsed().as_secs_f64());
    let (w, h) = (out.width as usize, out.height as usize);
    write_pfm_map(Path::new("disparity.pfm"), &FloatMap::new(w, h, out.disparity.clone())?)?;
    if let (Some(f), Some(b)) = (args.get(3), args.get(4)) {
        let depth = out.depth(f.parse()?, b.parse()?);
        write_depth_pfm(Path::new("depth.pfm"), &FloatMap::new(w, h, depth)?)?;
    }
    Ok(())
}
