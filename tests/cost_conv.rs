//! Rows 36-37 fused (`ops::cost_conv`) against their definition on the CPU: the cost volume
//! by subtraction, then the 3x3x3 convolution over it.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::ops::conv::{ConvSpec, ConvWeights};
use drnet_wgpu::ops::cost_conv::{cost_conv, out_shape, scratch_shapes, GpuCostConvWeights};
use drnet_wgpu::ops::conv::{Slabs, Winograd};
use drnet_wgpu::reference;
use drnet_wgpu::Shape;
use std::sync::Arc;

fn weights(seed: u64, cout: u32, c: u32, bias: bool) -> ConvWeights {
    let mut r = rng(seed);
    let n = (cout * 2 * c * 27) as usize;
    // scaled so the outputs stay of the inputs' order
    let scale = 1.0 / (2.0 * c as f32 * 27.0).sqrt();
    let weight = uniform(&mut r, n).into_iter().map(|v| v * scale).collect();
    ConvWeights { cout, cin: 2 * c, k: [3, 3, 3], weight, bias: bias.then(|| uniform(&mut r, cout as usize)) }
}

/// The fused op on seeded features against the volume-then-convolution reference, with the
/// maps in one scratch tensor and in two; the output and the maps start poisoned, so a voxel
/// the kernel misses, or a map it reads unwritten, fails.
fn check(s: Shape, planes: u32, cout: u32, relu: bool, bias: bool) {
    let g = gpu();
    let mut r = rng(s.numel() as u64 * 7 + planes as u64 * 3 + cout as u64);
    let (fl, fr) = (uniform(&mut r, s.numel()), uniform(&mut r, s.numel()));
    let cw = weights(planes as u64 + 11, cout, s.c, bias);
    let (volume, sv) = reference::cost_volume::cost_volume(&fl, &fr, s, planes);
    let spec = ConvSpec::d3(3, 1, 1, relu);
    let (want, so) = reference::conv::conv(&volume, sv, &cw, &spec, None);
    let slabs = Arc::new(Slabs::new(g).unwrap());
    let w = GpuCostConvWeights::new(g, &cw, relu, Winograd::Default, &slabs).unwrap();
    assert_eq!(out_shape(&w, s, planes), so);
    let (tl, tr) = (upload(s, &fl, "fl"), upload(s, &fr, "fr"));
    // no allocation limit: one tensor; a limit of 0: two
    for limit in [u64::MAX, 0] {
        let out = poisoned(so, "row 37");
        let maps: Vec<_> = scratch_shapes(&w, s, limit).into_iter().map(|m| poisoned(m, "maps")).collect();
        assert_eq!(maps.len(), if limit == 0 { 2 } else { 1 });
        let refs: Vec<&_> = maps.iter().collect();
        run(g, &[&cost_conv(g, (&tl).into(), (&tr).into(), (&out).into(), &w, &refs).unwrap()]).unwrap();
        let what = format!("cost_conv {s} x {planes} -> {cout} (relu {relu}, bias {bias}, {} map tensors)", maps.len());
        assert_close(&what, &out.read(g).unwrap(), &want, 1e-5);
    }
}

#[test]
fn network_shape_small() {
    // 32 channels as in the network; sizes not multiples of 8; both masks' edges inside
    check(Shape::map(32, 9, 37), 12, 32, true, true);
    check(Shape::map(32, 11, 64), 16, 32, true, true);
}

#[test]
fn borders_overlap_and_more_planes_than_columns() {
    // W = 5: every voxel is near a border; planes > W: whole planes are masked
    check(Shape::map(8, 6, 5), 9, 8, false, true);
    check(Shape::map(4, 3, 13), 3, 4, true, false);
    check(Shape::map(8, 4, 7), 1, 8, false, false);
    check(Shape::map(8, 4, 9), 2, 12, true, true);
}

#[test]
fn owns_its_maps_and_rejects_bad_shapes() {
    let g = gpu();
    let s = Shape::map(8, 5, 19);
    let mut r = rng(5);
    let (fl, fr) = (uniform(&mut r, s.numel()), uniform(&mut r, s.numel()));
    let cw = weights(3, 8, 8, true);
    let (volume, sv) = reference::cost_volume::cost_volume(&fl, &fr, s, 7);
    let (want, so) = reference::conv::conv(&volume, sv, &cw, &ConvSpec::d3(3, 1, 1, true), None);
    let slabs = Arc::new(Slabs::new(g).unwrap());
    let w = GpuCostConvWeights::new(g, &cw, true, Winograd::Default, &slabs).unwrap();
    let (tl, tr) = (upload(s, &fl, "fl"), upload(s, &fr, "fr"));
    let out = poisoned(so, "out");
    let op = cost_conv(g, (&tl).into(), (&tr).into(), (&out).into(), &w, &[]).unwrap();
    assert_eq!(op.owned.len(), 1);
    run(g, &[&op]).unwrap();
    assert_close("cost_conv (own maps)", &out.read(g).unwrap(), &want, 1e-5);
    // a wrong output depth-width pairing, features of other channels, a small scratch
    let bad = poisoned(Shape::new(8, 7, 5, 18), "bad");
    assert!(cost_conv(g, (&tl).into(), (&tr).into(), (&bad).into(), &w, &[]).is_err());
    let other = upload(Shape::map(4, 5, 19), &fl[..4 * 95], "other");
    assert!(cost_conv(g, (&other).into(), (&other).into(), (&out).into(), &w, &[]).is_err());
    let small = poisoned(Shape::map(8, 5, 19), "small");
    let two = scratch_shapes(&w, s, 0);
    let (ml, mr) = (poisoned(two[0], "maps fL"), poisoned(two[1], "maps fR"));
    assert!(cost_conv(g, (&tl).into(), (&tr).into(), (&out).into(), &w, &[&ml, &small]).is_err());
    // one tensor must hold both views' maps
    assert!(cost_conv(g, (&tl).into(), (&tr).into(), (&out).into(), &w, &[&ml]).is_err());
    assert!(cost_conv(g, (&tl).into(), (&tr).into(), (&out).into(), &w, &[&ml, &mr, &ml]).is_err());
    // the scratch tensors given are used
    let out2 = poisoned(so, "out2");
    run(g, &[&cost_conv(g, (&tl).into(), (&tr).into(), (&out2).into(), &w, &[&ml, &mr]).unwrap()]).unwrap();
    assert_close("cost_conv (given maps)", &out2.read(g).unwrap(), &want, 1e-5);
    // weights it cannot split
    let mut odd = weights(4, 6, 8, false);
    assert!(GpuCostConvWeights::new(g, &odd, true, Winograd::Default, &slabs).is_err());
    odd = ConvWeights { k: [1, 3, 3], weight: vec![0.0; 8 * 16 * 9], ..weights(4, 8, 8, false) };
    assert!(GpuCostConvWeights::new(g, &odd, true, Winograd::Default, &slabs).is_err());
}
