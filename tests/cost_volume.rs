//! Cost volume kernel against the CPU reference, and a hand-computed case.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::ops::cost_volume::{cost_volume, out_shape};
use drnet_wgpu::reference;
use drnet_wgpu::Shape;

fn check(s: Shape, planes: u32) {
    let g = gpu();
    let mut r = rng(s.numel() as u64 * 31 + planes as u64);
    let (fl, fr) = (uniform(&mut r, s.numel()), uniform(&mut r, s.numel()));
    let (want, so) = reference::cost_volume::cost_volume(&fl, &fr, s, planes);
    assert_eq!(so, out_shape(s, planes));
    let (tl, tr) = (upload(s, &fl, "fl"), upload(s, &fr, "fr"));
    let out = poisoned(so, "cost");
    run(g, &[&cost_volume(g, (&tl).into(), (&tr).into(), (&out).into()).unwrap()]).unwrap();
    assert_close(&format!("cost volume {s} x {planes}"), &out.read(g).unwrap(), &want, 1e-5);
    if so.c % 4 != 0 {
        let t = out.read_texels(g).unwrap();
        let last = ((so.c4() - 1) * so.d * so.h * so.w) as usize;
        assert!(t[last..].iter().all(|v| v[(so.c % 4) as usize..].iter().all(|&x| x == 0.0)), "padding lanes");
    }
}

#[test]
fn network_channels_odd_sizes() {
    // 32 + 32 channels as in the network, sizes not multiples of 8, planes < W and > W
    check(Shape::map(32, 9, 21), 12);
    check(Shape::map(32, 5, 7), 12);
    check(Shape::map(32, 34, 60), 48);
}

#[test]
fn any_channel_count() {
    // C = 3 (2C = 6: groups mix left and right halves), C = 5, C = 1, C = 4
    check(Shape::map(3, 7, 11), 6);
    check(Shape::map(5, 6, 9), 4);
    check(Shape::map(1, 4, 5), 7);
    check(Shape::map(4, 3, 10), 3);
}

/// 1 channel, 1 x 4 maps fL = [1, 2, 3, 4], fR = [10, 20, 30, 40], 3 planes, by hand.
#[test]
fn hand_computed() {
    let g = gpu();
    let s = Shape::map(1, 1, 4);
    let (fl, fr) = ([1.0f32, 2.0, 3.0, 4.0], [10.0f32, 20.0, 30.0, 40.0]);
    let (tl, tr) = (upload(s, &fl, "fl"), upload(s, &fr, "fr"));
    let out = poisoned(out_shape(s, 3), "cost");
    run(g, &[&cost_volume(g, (&tl).into(), (&tr).into(), (&out).into()).unwrap()]).unwrap();
    let got = out.read(g).unwrap();
    #[rustfmt::skip]
    let want = [
        // left: fL(x) - fR(x - d), 0 where x < d
        -9.0, -18.0, -27.0, -36.0,   // d = 0
        0.0, -8.0, -17.0, -26.0,     // d = 1: 2-10, 3-20, 4-30
        0.0, 0.0, -7.0, -16.0,       // d = 2: 3-10, 4-20
        // right: fR(x) - fL(x + d), 0 where x + d >= 4
        9.0, 18.0, 27.0, 36.0,       // d = 0
        8.0, 17.0, 26.0, 0.0,        // d = 1: 10-2, 20-3, 30-4
        7.0, 16.0, 0.0, 0.0,         // d = 2: 10-3, 20-4
    ];
    assert_eq!(got, want);
    let (r, _) = reference::cost_volume::cost_volume(&fl, &fr, s, 3);
    assert_eq!(r, want);
}

#[test]
fn features_from_slices_and_rejects_bad_shapes() {
    // fL, fR are channel slices of 8-channel maps
    let g = gpu();
    let s8 = Shape::map(8, 6, 13);
    let mut r = rng(9);
    let (a, b) = (uniform(&mut r, s8.numel()), uniform(&mut r, s8.numel()));
    let (ta, tb) = (upload(s8, &a, "a"), upload(s8, &b, "b"));
    let s4 = Shape::map(4, 6, 13);
    let plane = 6 * 13;
    let (want, so) = reference::cost_volume::cost_volume(&a[4 * plane..], &b[..4 * plane], s4, 5);
    let out = poisoned(so, "cost");
    run(g, &[&cost_volume(g, ta.slice(4, 4).unwrap(), tb.slice(0, 4).unwrap(), (&out).into()).unwrap()]).unwrap();
    assert_close("slices", &out.read(g).unwrap(), &want, 1e-5);
    let bad = poisoned(Shape::new(16, 5, 6, 13), "bad");
    assert!(cost_volume(g, (&ta).into(), (&tb).into(), bad.slice(0, 8).unwrap()).is_err());
}
