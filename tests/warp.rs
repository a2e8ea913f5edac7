//! Horizontal warp against the CPU reference, and a hand-computed case.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::gpu::Chans;
use drnet_wgpu::ops::warp::warp;
use drnet_wgpu::reference;
use drnet_wgpu::Shape;

/// Disparities in [-4, W + 4): fractional, past both borders, and some whole numbers.
fn disparities(seed: u64, h: u32, w: u32) -> Vec<f32> {
    let mut r = rng(seed);
    uniform(&mut r, (h * w) as usize)
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            let d = (v + 1.0) * 0.5 * (w as f32 + 8.0) - 4.0;
            if i % 7 == 0 { d.round() } else { d }
        })
        .collect()
}

#[test]
fn image_and_disparity_maps() {
    let g = gpu();
    for (i, (h, w)) in [(7u32, 13u32), (16, 9), (1, 5), (33, 47)].into_iter().enumerate() {
        // IR (3 ch) warped by DL = channel 0 of a 2-ch d3; DR = channel 1 of d3 warped by DL
        let s3 = Shape::map(3, h, w);
        let img = uniform(&mut rng(10 + i as u64), s3.numel());
        let dl = disparities(20 + i as u64, h, w);
        let dr = disparities(30 + i as u64, h, w);
        let mut d3 = dl.clone();
        d3.extend(&dr);
        let s2 = Shape::map(2, h, w);
        let (timg, td3) = (upload(s3, &img, "ir"), upload(s2, &d3, "d3"));
        let out = poisoned(s3, "warped");
        run(g, &[&warp(g, (&timg).into(), Chans::channel(&td3, 0).unwrap(), (&out).into()).unwrap()]).unwrap();
        assert_close(&format!("image {h}x{w}"), &out.read(g).unwrap(), &reference::warp::warp(&img, s3, &dl), 1e-5);
        let s1 = Shape::map(1, h, w);
        let out1 = poisoned(s1, "warped dr");
        run(g, &[&warp(g, Chans::channel(&td3, 1).unwrap(), Chans::channel(&td3, 0).unwrap(), (&out1).into()).unwrap()]).unwrap();
        assert_close(&format!("disparity {h}x{w}"), &out1.read(g).unwrap(), &reference::warp::warp(&dr, s1, &dl), 1e-5);
    }
}

#[test]
fn unaligned_multi_group_input() {
    // channels 1..7 of an 8-channel map (two output groups, each gathering from two texels)
    let g = gpu();
    let (h, w) = (6, 19);
    let s8 = Shape::map(8, h, w);
    let x = uniform(&mut rng(40), s8.numel());
    let d = disparities(41, h, w);
    let (tx, td) = (upload(s8, &x, "x"), upload(Shape::map(1, h, w), &d, "d"));
    let s6 = Shape::map(6, h, w);
    let out = poisoned(s6, "out");
    run(g, &[&warp(g, Chans::new(&tx, 1, 6).unwrap(), (&td).into(), (&out).into()).unwrap()]).unwrap();
    let plane = (h * w) as usize;
    assert_close("1..7", &out.read(g).unwrap(), &reference::warp::warp(&x[plane..7 * plane], s6, &d), 1e-5);
}

/// X = [0, 10, 20, 30], D = [0, 0.5, 1.25, -1]: x = 0 samples 0 -> 0; x = 1 samples 0.5
/// -> 5; x = 2 samples 0.75 -> 7.5; x = 3 samples 4, clamped to 3 -> 30. A second row with
/// D = [3, 2, 9, 0] samples 0 (clamped from -3), 0 (from -1), 0 (from -7), 3 -> 0, 0, 0, 30.
#[test]
fn hand_computed() {
    let g = gpu();
    let s = Shape::map(1, 2, 4);
    let x = [0.0f32, 10.0, 20.0, 30.0, 0.0, 10.0, 20.0, 30.0];
    let d = [0.0f32, 0.5, 1.25, -1.0, 3.0, 2.0, 9.0, 0.0];
    let (tx, td) = (upload(s, &x, "x"), upload(s, &d, "d"));
    let out = poisoned(s, "out");
    run(g, &[&warp(g, (&tx).into(), (&td).into(), (&out).into()).unwrap()]).unwrap();
    let want = [0.0f32, 5.0, 7.5, 30.0, 0.0, 0.0, 0.0, 30.0];
    assert_eq!(out.read(g).unwrap(), want);
    assert_eq!(reference::warp::warp(&x, s, &d), want);
}

#[test]
fn rejects_bad_shapes() {
    let g = gpu();
    let s = Shape::map(3, 4, 5);
    let x = upload(s, &vec![0.0; s.numel()], "x");
    let d2 = upload(Shape::map(2, 4, 5), &[0.0; 40], "d2");
    let out = poisoned(s, "out");
    assert!(warp(g, (&x).into(), (&d2).into(), (&out).into()).is_err());
    let d = upload(Shape::map(1, 4, 6), &[0.0; 24], "d");
    assert!(warp(g, (&x).into(), (&d).into(), (&out).into()).is_err());
}
