//! The Winograd convolutions against the CPU reference of the direct convolution: the
//! network's shapes, dilations and channel counts, odd sizes, channel slices, slabs, NaN-poisoned
//! outputs; which layers take Winograd, and what it refuses.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::ops::conv::{conv, ConvSpec, ConvWeights, GpuConvWeights};
use drnet_wgpu::ops::conv::{Role, Slabs, Variant, Winograd};

/// The engine's default choice ([`drnet_wgpu::ops::conv::choose`] under [`Winograd::Default`]).
fn choose(cw: &drnet_wgpu::ops::conv::ConvWeights, spec: &ConvSpec, slabs: &Slabs, role: Role) -> Option<Variant> {
    drnet_wgpu::ops::conv::choose(cw, spec, slabs, role, Winograd::Default)
}
use drnet_wgpu::reference;
use drnet_wgpu::Shape;
use std::sync::{Arc, OnceLock};

/// The default slabs, shared by the tests as a network's layers share them.
fn slabs() -> &'static Arc<Slabs> {
    static S: OnceLock<Arc<Slabs>> = OnceLock::new();
    S.get_or_init(|| Arc::new(Slabs::new(gpu()).unwrap()))
}

/// Slabs of one block of 512 tiles for `cin` -> `cout` channels at `taps` taps.
fn one_block(cin: u32, cout: u32, taps: u32) -> Arc<Slabs> {
    let bytes = |c: u32| (c.div_ceil(4) * taps * 512 * 16) as u64;
    Arc::new(Slabs::with_sizes(gpu(), bytes(cin), bytes(cout)).unwrap())
}

/// Runs `variant` in `slabs` on seeded data and compares with the reference; returns the
/// relative L2 error.
fn check_with(name: &str, s: Shape, cw: &ConvWeights, spec: ConvSpec, variant: Variant, with_residual: bool, slabs: &Arc<Slabs>) -> f64 {
    let g = gpu();
    let w = GpuConvWeights::winograd(g, cw, &spec, variant, slabs).unwrap();
    assert_eq!(w.winograd, Some(variant));
    let (out, want) = conv_vs_reference(s, cw, &spec, &w, with_residual, 0x3a1e);
    let so = spec.out_shape(s, cw.cout, cw.k).unwrap();
    let got = out.read(g).unwrap();
    let e = rel_l2(&got, &want);
    println!("{name}: {variant} relative L2 error {e:.2e}");
    assert_close(name, &got, &want, 1e-5);
    // the padding lanes of the last channel group stay zero
    if !so.c.is_multiple_of(4) {
        let texels = out.read_texels(g).unwrap();
        let last = (so.c4() - 1) * so.d * so.h * so.w;
        for t in &texels[last as usize..] {
            assert!(t[(so.c % 4) as usize..].iter().all(|&v| v == 0.0), "{name}: padding channels {t:?}");
        }
    }
    e
}

fn check(name: &str, s: Shape, cw: &ConvWeights, spec: ConvSpec, variant: Variant, with_residual: bool) -> f64 {
    check_with(name, s, cw, spec, variant, with_residual, slabs())
}

#[test]
fn f2x2x2_f2x4x4_and_f4x4x4_the_cost_filter_shapes() {
    for variant in [Variant::F2x2x2, Variant::F2x4x4, Variant::F4x4x4] {
        // rows 37-38, the D/8 blocks' dilations 1, 2, 4 (odd sizes, partial tiles), the
        // 96-channel fusion row
        check("64->32", Shape::new(64, 6, 9, 14), &conv_weights(1, 32, 64, [3, 3, 3], false), ConvSpec::d3(3, 1, 1, true), variant, false);
        for (i, d) in [1u32, 2, 4].into_iter().enumerate() {
            let cw = conv_weights(2 + i as u64, 32, 32, [3, 3, 3], false);
            check(&format!("32->32 dil {d}"), Shape::new(32, 7, 11, 13), &cw, ConvSpec::d3(3, 1, d, true), variant, d == 1);
        }
        check("96->32", Shape::new(96, 5, 6, 9), &conv_weights(5, 32, 96, [3, 3, 3], false), ConvSpec::d3(3, 1, 1, true), variant, false);
    }
}

#[test]
fn f2x2x2_f2x4x4_and_f4x4x4_odd_channels_bias_and_tiny_volumes() {
    for variant in [Variant::F2x2x2, Variant::F2x4x4, Variant::F4x4x4] {
        // 18 -> 20 channels: partial input and output groups, a second output tile half used
        check("18->20 bias", Shape::new(18, 3, 5, 7), &conv_weights(6, 20, 18, [3, 3, 3], true), ConvSpec::d3(3, 1, 1, false), variant, true);
        check("16->30 1x1x1", Shape::new(16, 1, 1, 1), &conv_weights(7, 30, 16, [3, 3, 3], true), ConvSpec::d3(3, 1, 1, true), variant, false);
        // dilation 4 on a volume smaller than the dilated kernel in depth
        check("32->32 dil 4 shallow", Shape::new(32, 3, 10, 12), &conv_weights(8, 32, 32, [3, 3, 3], false), ConvSpec::d3(3, 1, 4, true), variant, false);
    }
}

#[test]
fn f2x2_and_f4x4_the_feature_and_refinement_shapes() {
    for variant in [Variant::F2x2, Variant::F4x4] {
        // res blocks (32/64/128 channels, residual), the first 64 and 128 blocks' channel changes
        check("32->32 res", Shape::map(32, 17, 23), &conv_weights(10, 32, 32, [1, 3, 3], false), ConvSpec::d2(3, 1, 1, false), variant, true);
        check("32->64", Shape::map(32, 9, 21), &conv_weights(11, 64, 32, [1, 3, 3], false), ConvSpec::d2(3, 1, 1, true), variant, false);
        check("64->128", Shape::map(64, 7, 10), &conv_weights(12, 128, 64, [1, 3, 3], false), ConvSpec::d2(3, 1, 1, true), variant, false);
        // the vortex pooling's and refinement's dilations
        for (i, d) in [2u32, 3, 4, 5, 8, 15].into_iter().enumerate() {
            let cw = conv_weights(20 + i as u64, 16, 24, [1, 3, 3], true);
            check(&format!("24->16 dil {d}"), Shape::map(24, 19, 37), &cw, ConvSpec::d2(3, 1, d, true), variant, d == 8);
        }
    }
    // row 34's 704 input channels
    for variant in [Variant::F2x2, Variant::F4x4] {
        check("704->128", Shape::map(704, 6, 9), &conv_weights(30, 128, 704, [1, 3, 3], false), ConvSpec::d2(3, 1, 1, true), variant, false);
    }
}

#[test]
fn slabs_into_and_from_channel_slices() {
    let g = gpu();
    // input = channels 8..40 of a 40-channel map, output = channels 32..64 of a 64-channel one,
    // residual = channels 4..36 of a 40-channel map; small slab textures: several slabs
    let (h, w) = (23, 45);
    let s = Shape::map(32, h, w);
    let cw = conv_weights(40, 32, 32, [1, 3, 3], true);
    let spec = ConvSpec::d2(3, 1, 2, true);
    let mut r = rng(41);
    let big = uniform(&mut r, (40 * h * w) as usize);
    let rbig = uniform(&mut r, (40 * h * w) as usize);
    let plane = h as usize * w as usize;
    let (want, _) = reference::conv::conv(&big[8 * plane..], s, &cw, &spec, Some(&rbig[4 * plane..36 * plane]));
    let input = upload(Shape::map(40, h, w), &big, "big");
    let res = upload(Shape::map(40, h, w), &rbig, "res");
    for variant in [Variant::F2x2, Variant::F4x4] {
        let out = poisoned(Shape::map(64, h, w), "cat");
        // one block of 512 tiles a slab
        let wt = GpuConvWeights::winograd(g, &cw, &spec, variant, &one_block(32, 32, variant.taps())).unwrap();
        let op = conv(g, input.slice(8, 32).unwrap(), out.slice(32, 32).unwrap(), &wt, &spec, Some(res.slice(4, 32).unwrap()), None).unwrap();
        run(g, &[&op]).unwrap();
        let got = out.read(g).unwrap();
        assert_close(&format!("{variant} slices"), &got[32 * plane..], &want, 1e-5);
        assert!(got[..32 * plane].iter().all(|v| v.is_nan()), "{variant}: wrote outside its slice");
    }
}

#[test]
fn slabs_of_one_block_cover_a_volume() {
    // 7 x 30 x 40 outputs: 4 x 15 x 20 = 1200 tiles, three slabs of 512 (the last partial)
    let cw = conv_weights(50, 32, 32, [3, 3, 3], true);
    check_with("32->32 slabs", Shape::new(32, 7, 30, 40), &cw, ConvSpec::d3(3, 1, 1, true), Variant::F2x2x2, true, &one_block(32, 32, 64));
    // 9 x 40 x 70 outputs at F(4x4x4): 3 x 10 x 18 = 540 tiles, two slabs
    check_with("32->32 slabs", Shape::new(32, 9, 40, 70), &cw, ConvSpec::d3(3, 1, 2, true), Variant::F4x4x4, false, &one_block(32, 32, 216));
    // the same at F(2x4x4): 6 x 10 x 18 = 1080 tiles, three slabs
    check_with("32->32 slabs", Shape::new(32, 9, 40, 70), &cw, ConvSpec::d3(3, 1, 2, true), Variant::F2x4x4, true, &one_block(32, 32, 144));
    // slabs too small for one block are refused
    let small = Arc::new(Slabs::with_sizes(gpu(), 1 << 20, 1 << 20).unwrap());
    assert!(GpuConvWeights::winograd(gpu(), &cw, &ConvSpec::d3(3, 1, 1, true), Variant::F2x2x2, &small).is_err());
    assert_eq!(choose(&cw, &ConvSpec::d3(3, 1, 1, true), &small, Role::BeforeRegression), None);
}

#[test]
fn f4x4_error_is_within_the_direct_bound() {
    // the error of F(4x4, 3x3) grows with the channel count: the widest layers of the network
    let e = check("128->128", Shape::map(128, 20, 28), &conv_weights(60, 128, 128, [1, 3, 3], false), ConvSpec::d2(3, 1, 1, true), Variant::F4x4, true);
    let e2 = check("128->128", Shape::map(128, 20, 28), &conv_weights(60, 128, 128, [1, 3, 3], false), ConvSpec::d2(3, 1, 1, true), Variant::F2x2, true);
    println!("128->128: F(4x4) {e:.2e}, F(2x2) {e2:.2e}");
}

#[test]
fn which_layers_take_winograd() {
    let s = slabs();
    let d3 = ConvSpec::d3(3, 1, 1, true);
    let d2 = ConvSpec::d2(3, 1, 1, true);
    const B: Role = Role::BeforeRegression;
    assert_eq!(choose(&conv_weights(1, 32, 32, [3, 3, 3], false), &d3, s, B), Some(Variant::F2x4x4));
    assert_eq!(choose(&conv_weights(1, 32, 32, [3, 3, 3], false), &ConvSpec::d3(3, 1, 4, true), s, B), Some(Variant::F2x4x4));
    assert_eq!(choose(&conv_weights(1, 32, 96, [3, 3, 3], false), &d3, s, B), Some(Variant::F2x4x4));
    assert_eq!(choose(&conv_weights(1, 128, 128, [1, 3, 3], false), &d2, s, B), Some(Variant::F2x2));
    assert_eq!(choose(&conv_weights(1, 128, 704, [1, 3, 3], false), &d2, s, B), Some(Variant::F2x2));
    // the direct kernel: stride 2, the 2-channel heads, tiny inputs, 1x1 convs
    assert_eq!(choose(&conv_weights(1, 32, 32, [3, 3, 3], false), &ConvSpec::d3(3, 2, 1, true), s, B), None);
    assert_eq!(choose(&conv_weights(1, 32, 32, [1, 3, 3], false), &ConvSpec::d2(3, 2, 1, true), s, B), None);
    assert_eq!(choose(&conv_weights(1, 2, 32, [3, 3, 3], false), &d3, s, B), None);
    assert_eq!(choose(&conv_weights(1, 16, 6, [1, 3, 3], false), &d2, s, B), None);
    assert_eq!(choose(&conv_weights(1, 32, 128, [1, 1, 1], false), &ConvSpec::d2(1, 1, 1, false), s, B), None);
    // after the regression (the refinement network): F(4x4, 3x3)
    assert_eq!(choose(&conv_weights(1, 32, 32, [1, 3, 3], false), &d2, s, Role::AfterRegression), Some(Variant::F4x4));
    assert_eq!(choose(&conv_weights(1, 32, 32, [1, 3, 3], false), &ConvSpec::d2(3, 1, 8, true), s, Role::AfterRegression), Some(Variant::F4x4));
    assert_eq!(choose(&conv_weights(1, 2, 32, [1, 3, 3], false), &d2, s, Role::AfterRegression), None);
    // the 128-channel feature blocks: F(2x2, 3x3) as before the regression, dilated or not (F(4x4)
    // there is over the occlusion's bound on SwiftShader); their 1x1 downsample direct
    const F: Role = Role::Features128;
    assert_eq!(choose(&conv_weights(1, 128, 128, [1, 3, 3], false), &d2, s, F), Some(Variant::F2x2));
    assert_eq!(choose(&conv_weights(1, 128, 128, [1, 3, 3], false), &ConvSpec::d2(3, 1, 2, true), s, F), Some(Variant::F2x2));
    assert_eq!(choose(&conv_weights(1, 128, 64, [1, 1, 1], false), &ConvSpec::d2(1, 1, 1, false), s, F), None);
}

#[test]
fn winograd_refuses_what_it_cannot_compute() {
    let (g, s) = (gpu(), slabs());
    // stride 2
    assert!(GpuConvWeights::winograd(g, &conv_weights(1, 32, 32, [3, 3, 3], false), &ConvSpec::d3(3, 2, 1, true), Variant::F2x2x2, s).is_err());
    // the wrong kernel size for the variant
    assert!(GpuConvWeights::winograd(g, &conv_weights(1, 32, 32, [1, 3, 3], false), &ConvSpec::d2(3, 1, 1, true), Variant::F2x2x2, s).is_err());
    // weights packed for stride 1 run with a stride-2 spec
    let w = GpuConvWeights::winograd(g, &conv_weights(1, 32, 32, [1, 3, 3], false), &ConvSpec::d2(3, 1, 1, true), Variant::F2x2, s).unwrap();
    let x = upload(Shape::map(32, 8, 8), &vec![0.5; 32 * 64], "x");
    let y = poisoned(Shape::map(32, 4, 4), "y");
    assert!(conv(g, (&x).into(), (&y).into(), &w, &ConvSpec::d2(3, 2, 1, true), None, None).is_err());
}
