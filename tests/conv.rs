//! conv2d / conv3d kernel against the CPU reference, and hand-computed cases.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::ops::conv::{conv, ConvSpec, ConvWeights, GpuConvWeights};
use drnet_wgpu::reference;
use drnet_wgpu::Shape;

/// Runs the GPU conv and the reference on seeded data and compares.
fn check(name: &str, s: Shape, cw: &ConvWeights, spec: ConvSpec, with_residual: bool) {
    let w = GpuConvWeights::new(gpu(), cw).unwrap();
    let (out, want) = conv_vs_reference(s, cw, &spec, &w, with_residual, 0x5eed);
    assert_close(name, &out.read(gpu()).unwrap(), &want, 1e-5);
}

#[test]
fn conv2d_first_layer_stride2_odd_size() {
    check("3->32 s2", Shape::map(3, 13, 19), &conv_weights(1, 32, 3, [1, 3, 3], false), ConvSpec::d2(3, 2, 1, true), false);
}

#[test]
fn conv2d_residual_relu() {
    check("32->32 res", Shape::map(32, 9, 21), &conv_weights(2, 32, 32, [1, 3, 3], false), ConvSpec::d2(3, 1, 1, true), true);
}

#[test]
fn conv2d_vortex_dilations() {
    for (i, d) in [2u32, 3, 5, 15].into_iter().enumerate() {
        let cw = conv_weights(10 + i as u64, 16, 12, [1, 3, 3], false);
        check(&format!("dil {d}"), Shape::map(12, 17, 23), &cw, ConvSpec::d2(3, 1, d, true), false);
    }
}

#[test]
fn conv2d_1x1_bias_and_small_cout() {
    check("1x1 128->32", Shape::map(128, 7, 11), &conv_weights(3, 32, 128, [1, 1, 1], true), ConvSpec::d2(1, 1, 1, false), false);
    check("3x3 32->2", Shape::map(32, 7, 11), &conv_weights(4, 2, 32, [1, 3, 3], true), ConvSpec::d2(3, 1, 1, false), false);
    check("3x3 6->16", Shape::map(6, 7, 11), &conv_weights(5, 16, 6, [1, 3, 3], false), ConvSpec::d2(3, 1, 1, true), false);
    check("3x3 32->8", Shape::map(32, 5, 9), &conv_weights(6, 8, 32, [1, 3, 3], true), ConvSpec::d2(3, 1, 1, true), false);
}

/// Narrow tiles (OC4 1 and 2) at x dilation 1 and stride 1 take the row-window pipeline
/// (ROW3); the same shapes at x dilation 2 or stride 2 take the per-tap one.
#[test]
fn narrow_tiles_row_window_and_per_tap() {
    for (i, cout) in [1u32, 2, 4, 6, 8].into_iter().enumerate() {
        let seed = 60 + i as u64;
        check(&format!("3d {cout} res"), Shape::new(12, 5, 7, 19), &conv_weights(seed, cout, 12, [3, 3, 3], true),
              ConvSpec::d3(3, 1, 1, true), true);
        check(&format!("2d {cout} dil 2"), Shape::map(12, 9, 21), &conv_weights(seed + 10, cout, 12, [1, 3, 3], false),
              ConvSpec::d2(3, 1, 2, true), false);
        check(&format!("3d {cout} s2"), Shape::new(8, 5, 7, 19), &conv_weights(seed + 20, cout, 8, [3, 3, 3], false),
              ConvSpec::d3(3, 2, 1, false), false);
    }
    // one output group over three input chunks (250 groups, 113 per 64 KiB window of 3x3 taps)
    let cw = conv_weights(90, 2, 1000, [1, 3, 3], true);
    let w = GpuConvWeights::new(gpu(), &cw).unwrap();
    assert_eq!((w.oc4, w.chunks), (1, 3));
    check("2d 1000->2 chunked", Shape::map(1000, 5, 11), &cw, ConvSpec::d2(3, 1, 1, true), true);
}

#[test]
fn conv2d_chunked_input_channels() {
    // 200 channels: 2 chunks (even), 300: 3 chunks (odd), 704: the fusion conv of row 34
    for (i, cin) in [200u32, 300, 704].into_iter().enumerate() {
        let cw = conv_weights(20 + i as u64, 20, cin, [1, 3, 3], false);
        let w = GpuConvWeights::new(gpu(), &cw).unwrap();
        assert!(w.chunks > 1);
        check(&format!("{cin}->20"), Shape::map(cin, 5, 10), &cw, ConvSpec::d2(3, 1, 1, true), true);
    }
}

#[test]
fn conv3d_dilations_and_residual() {
    for (i, d) in [1u32, 2, 4].into_iter().enumerate() {
        let cw = conv_weights(30 + i as u64, 32, 32, [3, 3, 3], false);
        check(&format!("3d dil {d}"), Shape::new(32, 6, 9, 13), &cw, ConvSpec::d3(3, 1, d, true), d == 1);
    }
}

#[test]
fn conv3d_stride2_and_chunks() {
    check("3d s2", Shape::new(32, 6, 10, 14), &conv_weights(40, 32, 32, [3, 3, 3], false), ConvSpec::d3(3, 2, 1, true), false);
    check("3d s2 odd", Shape::new(8, 5, 7, 9), &conv_weights(41, 8, 8, [3, 3, 3], false), ConvSpec::d3(3, 2, 1, true), false);
    check("3d 64->32", Shape::new(64, 4, 6, 10), &conv_weights(42, 32, 64, [3, 3, 3], false), ConvSpec::d3(3, 1, 1, true), false);
    check("3d 96->32", Shape::new(96, 4, 5, 9), &conv_weights(43, 32, 96, [3, 3, 3], false), ConvSpec::d3(3, 1, 1, true), false);
    check("3d head 32->2", Shape::new(32, 4, 6, 10), &conv_weights(44, 2, 32, [3, 3, 3], true), ConvSpec::d3(3, 1, 1, false), false);
}

#[test]
fn conv_into_and_from_channel_slices() {
    let g = gpu();
    let s = Shape::map(8, 6, 9);
    let mut r = rng(50);
    let big = uniform(&mut r, 16 * 6 * 9);
    let cw = conv_weights(51, 4, 8, [1, 3, 3], true);
    let spec = ConvSpec::d2(3, 1, 1, true);
    // input = channels 8..16 of a 16-channel tensor; output = channels 4..8 of an 8-channel one
    let (want, _) = reference::conv::conv(&big[8 * 54..], s, &cw, &spec, None);
    let input = upload(Shape::map(16, 6, 9), &big, "big");
    let out = poisoned(Shape::map(8, 6, 9), "cat");
    let w = GpuConvWeights::new(g, &cw).unwrap();
    let op = conv(g, input.slice(8, 8).unwrap(), out.slice(4, 4).unwrap(), &w, &spec, None, None).unwrap();
    run(g, &[&op]).unwrap();
    let got = out.read(g).unwrap();
    assert_close("slice", &got[4 * 54..], &want, 1e-5);
    assert!(got[..4 * 54].iter().all(|v| v.is_nan()), "wrote outside its slice");
}

/// 1 channel, all-ones 3x3x3 kernel, padding 1, on x = 1..27 (z-major): each output is the
/// sum of its in-range 3x3x3 neighbourhood, computed by hand.
#[test]
fn conv3d_hand_computed() {
    let g = gpu();
    let s = Shape::new(1, 3, 3, 3);
    let x: Vec<f32> = (1..=27).map(|v| v as f32).collect();
    let cw = ConvWeights { cout: 1, cin: 1, k: [3, 3, 3], weight: vec![1.0; 27], bias: Some(vec![0.5]) };
    let spec = ConvSpec::d3(3, 1, 1, false);
    let input = upload(s, &x, "x");
    let out = poisoned(s, "y");
    let w = GpuConvWeights::new(g, &cw).unwrap();
    run(g, &[&conv(g, (&input).into(), (&out).into(), &w, &spec, None, None).unwrap()]).unwrap();
    let y = out.read(g).unwrap();
    // centre: 1 + ... + 27 = 378; corner (0,0,0): 1+2+4+5 + 10+11+13+14 = 60
    assert_eq!(y[13], 378.5);
    assert_eq!(y[0], 60.5);
    // (z=1, y=1, x=0): x in {0,1}, all y, all z: sum of idx with x<2 = 378 - (3+6+9)-(12+15+18)-(21+24+27) = 243
    assert_eq!(y[12], 243.5);
    // reference agrees with the hand values
    let (r, _) = reference::conv::conv(&x, s, &cw, &spec, None);
    assert_eq!((r[13], r[0], r[12]), (378.5, 60.5, 243.5));
}

#[test]
fn conv_rejects_bad_shapes() {
    let g = gpu();
    let cw = conv_weights(60, 8, 8, [1, 3, 3], false);
    let w = GpuConvWeights::new(g, &cw).unwrap();
    let input = upload(Shape::map(4, 5, 5), &[1.0; 100], "x");
    let out = poisoned(Shape::map(8, 5, 5), "y");
    let e = conv(g, (&input).into(), (&out).into(), &w, &ConvSpec::d2(3, 1, 1, true), None, None);
    assert!(e.is_err());
}
