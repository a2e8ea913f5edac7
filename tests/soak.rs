//! A soak run, kept in CI: many small inferences in one engine, at two sizes, give the same
//! answers every time while device and host memory stay flat. In a test binary of its own,
//! because it reads the process-wide count of live texture memory and the process's RSS.
//!
//! CI runs 32 inferences (about 0.5 s each on lavapipe, even at 32x32: the tiny model's
//! 704-channel pooling stage is most of its 0.35 GMac); `DRNET_SOAK_RUNS=300 cargo test
//! --release --test soak` is the long soak.

mod common;
use common::{rng, uniform};
use std::path::Path;
use std::sync::Arc;

use drnet_wgpu::gpu::memory::host_rss_bytes;
use drnet_wgpu::gpu::tensor::live_texture_bytes;
use drnet_wgpu::{Engine, Gpu, RgbImage};

/// Inferences in CI; `DRNET_SOAK_RUNS` sets another count (at least 20).
const RUNS: usize = 32;

fn pair(w: usize, h: usize, seed: u64) -> (RgbImage, RgbImage) {
    let mut r = rng(seed);
    let l: Vec<f32> = uniform(&mut r, w * h * 3).iter().map(|v| 0.5 + 0.5 * v).collect();
    // right = left shifted by 2 px
    let mut rr = l.clone();
    for y in 0..h {
        for x in 0..w {
            let sx = (x + 2).min(w - 1);
            for c in 0..3 {
                rr[(y * w + x) * 3 + c] = l[(y * w + sx) * 3 + c];
            }
        }
    }
    (RgbImage::new(w, h, l).unwrap(), RgbImage::new(w, h, rr).unwrap())
}

#[test]
fn hundreds_of_inferences_keep_memory_flat_and_answers_equal() {
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_norefine.weights.safetensors");
    let engine = Engine::from_file(Arc::new(Gpu::from_env().unwrap()), &weights).unwrap();
    // mostly one size; every 8th run another, so the graph is rebuilt and freed again
    let (a, b) = (pair(32, 32, 1), pair(40, 24, 2));
    let plan = |(l, _): &(RgbImage, RgbImage)| {
        let need = engine.memory_need(l.height as u32, l.width as u32, engine.graph_options()).unwrap();
        need.parts.iter().find(|p| p.0 == "activations").unwrap().1
    };
    let (plan_a, plan_b) = (plan(&a), plan(&b));
    let runs = std::env::var("DRNET_SOAK_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(RUNS).max(20);
    let mut first: [Option<Vec<f32>>; 2] = [None, None];
    let mut rss_base = None;
    let mut rss_last = 0;
    for i in 0..runs {
        let (k, (l, r)) = if i % 8 == 7 { (1, &b) } else { (0, &a) };
        let out = engine.infer(l, r, &Default::default()).unwrap();
        match &first[k] {
            None => {
                assert!(out.disparity.iter().all(|v| v.is_finite()));
                first[k] = Some(out.disparity);
            }
            Some(d) => assert_eq!(&out.disparity, d, "run {i}: a different answer for the same pair"),
        }
        // device memory: exactly the current size's planned activations, run after run
        let want = if k == 0 { plan_a } else { plan_b };
        assert_eq!(live_texture_bytes(), want, "run {i}: live tensor memory is not the plan's");
        if let Some(rss) = host_rss_bytes() {
            if i == 10 {
                rss_base = Some(rss);
            }
            rss_last = rss;
        }
    }
    if let Some(base) = rss_base {
        let grown = rss_last as i64 - base as i64;
        println!("{runs} runs: host RSS {} MiB after 10 runs, {} MiB at the end ({grown:+} bytes)", base >> 20, rss_last >> 20);
        // a leak of the size of a run's buffers (the images, the outputs: ~50 KiB) or of a
        // command buffer a run would show over a long soak; 16 MiB is allocator slack
        assert!(grown < 16 << 20, "host memory grew by {grown} bytes over {} runs", runs - 10);
    } else {
        println!("{runs} runs: this system has no /proc/self/statm; host memory not checked");
    }
}
