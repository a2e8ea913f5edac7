//! Transposed conv3d and batch-norm folding against the CPU references, and hand cases.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::model::fold::{fold_conv, fold_deconv};
use drnet_wgpu::spec::BatchNorm;
use drnet_wgpu::ops::conv::{conv, ConvSpec, ConvWeights, GpuConvWeights};
use drnet_wgpu::ops::deconv3d::{deconv3d, DeconvWeights, GpuDeconvWeights};
use drnet_wgpu::reference;
use drnet_wgpu::Shape;

fn deconv_weights(seed: u64, cin: u32, cout: u32, bias: bool) -> DeconvWeights {
    let mut r = rng(seed);
    let scale = 1.0 / ((cin * 27) as f32).sqrt();
    DeconvWeights {
        cin,
        cout,
        weight: uniform(&mut r, (cin * cout * 27) as usize).into_iter().map(|v| v * scale).collect(),
        bias: bias.then(|| uniform(&mut r, cout as usize)),
    }
}

fn bn(seed: u64, c: usize) -> BatchNorm {
    let mut r = rng(seed);
    BatchNorm {
        weight: uniform(&mut r, c).into_iter().map(|v| 1.0 + 0.5 * v).collect(),
        bias: uniform(&mut r, c),
        running_mean: uniform(&mut r, c).into_iter().map(|v| 0.3 * v).collect(),
        running_var: uniform(&mut r, c).into_iter().map(|v| 1.0 + 0.8 * v).collect(),
        eps: 1e-5,
    }
}

fn check(name: &str, s: Shape, dw: &DeconvWeights, relu: bool, with_residual: bool) {
    let g = gpu();
    let mut r = rng(s.numel() as u64 + 99);
    let x = uniform(&mut r, s.numel());
    let so = dw.out_shape(s);
    let res = with_residual.then(|| uniform(&mut r, so.numel()));
    let (want, _) = reference::conv::deconv3d(&x, s, dw, relu, res.as_deref());
    let input = upload(s, &x, "x");
    let out = poisoned(so, "y");
    let rt = res.as_ref().map(|d| upload(so, d, "res"));
    let w = GpuDeconvWeights::new(g, dw).unwrap();
    let op = deconv3d(g, (&input).into(), (&out).into(), &w, relu, rt.as_ref().map(|t| t.into()), None).unwrap();
    run(g, &[&op]).unwrap();
    assert_close(name, &out.read(g).unwrap(), &want, 1e-5);
}

#[test]
fn deconv3d_matches_reference() {
    check("32->32", Shape::new(32, 3, 5, 7), &deconv_weights(1, 32, 32, false), true, false);
    check("8->4 bias residual", Shape::new(8, 2, 3, 9), &deconv_weights(2, 8, 4, true), false, true);
    check("odd sizes", Shape::new(4, 1, 1, 3), &deconv_weights(3, 4, 8, true), true, false);
    // the residual lands after the ReLU: negative sums come out as the residual alone
    check("32->32 relu, then residual", Shape::new(32, 3, 5, 7), &deconv_weights(4, 32, 32, true), true, true);
}

/// One input voxel of value 1 at (0,0,0), 1 channel: the output is the kernel itself,
/// shifted by -1 (o = 2i - 1 + k), so output (a-1, b-1, c-1) = w[a][b][c] for a, b, c >= 1.
#[test]
fn deconv3d_hand_computed() {
    let g = gpu();
    let s = Shape::new(1, 2, 2, 2);
    let mut x = vec![0.0f32; 8];
    x[0] = 1.0;
    x[7] = 2.0; // voxel (1,1,1): contributes 2 * w[k] at o = 1 + k for k = 0, 1 (o < 4)
    let weight: Vec<f32> = (0..27).map(|v| v as f32 + 1.0).collect();
    let dw = DeconvWeights { cin: 1, cout: 1, weight, bias: None };
    let input = upload(s, &x, "x");
    let so = dw.out_shape(s);
    let out = poisoned(so, "y");
    let w = GpuDeconvWeights::new(g, &dw).unwrap();
    run(g, &[&deconv3d(g, (&input).into(), (&out).into(), &w, false, None, None).unwrap()]).unwrap();
    let y = out.read(g).unwrap();
    let at = |z: usize, yy: usize, xx: usize| y[(z * 4 + yy) * 4 + xx];
    let k = |a: usize, b: usize, c: usize| (a * 9 + b * 3 + c + 1) as f32;
    assert_eq!(at(0, 0, 0), k(1, 1, 1)); // from voxel 0 only
    assert_eq!(at(1, 1, 1), k(2, 2, 2) + 2.0 * k(0, 0, 0)); // both voxels
    assert_eq!(at(3, 3, 3), 2.0 * k(2, 2, 2)); // voxel 7 only, k = 3 + 1 - 2 = 2
    assert_eq!(at(0, 3, 0), 0.0); // out of reach of voxel 0 (y needs k = 4) and voxel 7 (z needs k = -1)
    let (r, _) = reference::conv::deconv3d(&x, s, &dw, false, None);
    assert_eq!(r, y);
}

#[test]
fn batchnorm_folding_equals_conv_then_bn() {
    let g = gpu();
    let s = Shape::new(8, 3, 5, 6);
    let mut r = rng(7);
    let x = uniform(&mut r, s.numel());
    let cw = ConvWeights { cout: 12, cin: 8, k: [3, 3, 3], weight: uniform(&mut r, 12 * 8 * 27), bias: Some(uniform(&mut r, 12)) };
    let b = bn(8, 12);
    let spec = ConvSpec::d3(3, 1, 1, false);
    let (y, so) = reference::conv::conv(&x, s, &cw, &spec, None);
    let want = reference::batchnorm::batchnorm(&y, so, &b);
    let folded = fold_conv(&cw, &b).unwrap();
    let (got_cpu, _) = reference::conv::conv(&x, s, &folded, &spec, None);
    assert_close("folded conv (CPU)", &got_cpu, &want, 1e-6);
    let input = upload(s, &x, "x");
    let out = poisoned(so, "y");
    let w = GpuConvWeights::new(g, &folded).unwrap();
    run(g, &[&conv(g, (&input).into(), (&out).into(), &w, &spec, None, None).unwrap()]).unwrap();
    assert_close("folded conv (GPU)", &out.read(g).unwrap(), &want, 1e-5);

    // transposed conv + BN
    let dw = deconv_weights(9, 8, 4, false);
    let b = bn(10, 4);
    let (y, so) = reference::conv::deconv3d(&x, s, &dw, false, None);
    let want = reference::batchnorm::batchnorm(&y, so, &b);
    let (got, _) = reference::conv::deconv3d(&x, s, &fold_deconv(&dw, &b).unwrap(), false, None);
    assert_close("folded deconv (CPU)", &got, &want, 1e-6);
}

#[test]
fn batchnorm_rejects_bad_statistics() {
    let mut b = bn(11, 4);
    b.running_var[2] = -1.0;
    let cw = ConvWeights { cout: 4, cin: 1, k: [1, 1, 1], weight: vec![1.0; 4], bias: None };
    assert!(fold_conv(&cw, &b).is_err());
}
