//! Engine reuse. In a test binary of its own, because it reads the process-wide count of
//! live texture memory.

mod common;
use common::*;
use std::path::Path;
use std::sync::Arc;

use drnet_wgpu::{Engine, RgbImage};

fn weights_path(case: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(format!("{case}.weights.safetensors"))
}

/// Many inferences in one engine at two alternating sizes give identical results, and the
/// device memory of tensors stays bounded (the engine keeps one recorded graph).
#[test]
fn reuse_at_alternating_sizes() {
    let engine = Engine::from_file(Arc::new(drnet_wgpu::Gpu::from_env().unwrap()), &weights_path("tiny_refine")).unwrap();
    let pair = |w: u32, h: u32, seed: u64| {
        let mut r = rng(seed);
        let l: Vec<f32> = uniform(&mut r, (w * h * 3) as usize).iter().map(|v| 0.5 + 0.5 * v).collect();
        // right = left shifted by 3 px
        let mut rr = l.clone();
        for y in 0..h as usize {
            for x in 0..w as usize {
                let sx = (x + 3).min(w as usize - 1);
                for c in 0..3 {
                    rr[(y * w as usize + x) * 3 + c] = l[(y * w as usize + sx) * 3 + c];
                }
            }
        }
        (RgbImage::new(w as usize, h as usize, l).unwrap(), RgbImage::new(w as usize, h as usize, rr).unwrap())
    };
    let a = pair(64, 48, 1);
    let b = pair(70, 40, 2);
    let first_a = engine.infer(&a.0, &a.1, &Default::default()).unwrap();
    let first_b = engine.infer(&b.0, &b.1, &Default::default()).unwrap();
    assert!(first_a.disparity.iter().all(|v| v.is_finite()));
    let mut peak = 0;
    for _ in 0..3 {
        let ra = engine.infer(&a.0, &a.1, &Default::default()).unwrap();
        let rb = engine.infer(&b.0, &b.1, &Default::default()).unwrap();
        assert_eq!(ra.disparity, first_a.disparity);
        assert_eq!(ra.occlusion, first_a.occlusion);
        assert_eq!(rb.disparity, first_b.disparity);
        let live = drnet_wgpu::gpu::tensor::live_texture_bytes();
        if peak == 0 {
            peak = live;
        }
        assert!(live <= peak, "tensor memory grew from {peak} to {live} bytes");
    }
    // the same size twice in a row reuses the recorded graph: no new textures
    let before = drnet_wgpu::gpu::tensor::live_texture_bytes();
    engine.infer(&b.0, &b.1, &Default::default()).unwrap();
    assert_eq!(drnet_wgpu::gpu::tensor::live_texture_bytes(), before);
}
