//! The bundled weights (the default and the rooms fine-tune) load in the engine and give a sane
//! disparity on the bundled sample pair (Middlebury Motorcycle): finite, in range, with
//! structure (the near ground at the bottom has larger disparity than the far wall at the top).

mod common;
use std::path::Path;
use std::sync::Arc;

use drnet_wgpu::{Engine, Gpu, InferOptions, RgbImage};

fn sample(name: &str, w: u32, h: u32) -> RgbImage {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples").join(name);
    let img = image::open(&path).unwrap();
    // half the bundled size keeps the test short on a CPU adapter
    RgbImage::from_dynamic(&img.resize_exact(w, h, image::imageops::FilterType::Triangle)).unwrap()
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

#[test]
fn default_weights_on_the_sample_pair() {
    shipped_weights_on_the_sample_pair("weights/drnet-default.safetensors");
}

/// The snapshot fine-tuned on rooms (docs/training.md) is a weight file of the same model.
#[test]
fn rooms_weights_on_the_sample_pair() {
    shipped_weights_on_the_sample_pair("weights/drnet-rooms.safetensors");
}

fn shipped_weights_on_the_sample_pair(file: &str) {
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
    let engine = Engine::from_file(Arc::new(Gpu::from_env().unwrap()), &weights).unwrap();
    let maxdisp = engine.config().maxdisp as f32;
    let (w, h) = (185, 125);
    let out = engine.infer(&sample("left.png", w, h), &sample("right.png", w, h), &InferOptions::default()).unwrap();
    assert_eq!((out.width, out.height), (w, h));
    assert!(out.disparity.iter().all(|d| d.is_finite() && *d >= 0.0 && *d <= maxdisp), "disparity out of range");
    let occ = out.occlusion.as_ref().expect("the default model refines and predicts occlusion");
    assert!(occ.iter().all(|p| (0.0..=1.0).contains(p)));
    let rows = |y0: u32, y1: u32| median((y0..y1).flat_map(|y| (0..w).map(move |x| (y * w + x) as usize)).map(|i| out.disparity[i]).collect());
    let (top, bottom) = (rows(0, h / 6), rows(h - h / 6, h));
    eprintln!("median disparity: top rows {top:.2} px, bottom rows {bottom:.2} px");
    // ground truth at this scale: about 2-4 px at the top, 10-15 px at the bottom
    assert!(bottom > top + 3.0, "no near/far structure: top {top}, bottom {bottom}");
    let mean = out.disparity.iter().sum::<f32>() / out.disparity.len() as f32;
    let var = out.disparity.iter().map(|d| (d - mean).powi(2)).sum::<f32>() / out.disparity.len() as f32;
    assert!(var.sqrt() > 1.0, "disparity is nearly constant");
}
