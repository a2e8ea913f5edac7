//! Average pooling (k x k box, count_include_pad=False) and global average pooling against
//! the CPU reference, and hand-computed border cases.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::ops::pool::{avg_pool, global_avg_pool};
use drnet_wgpu::reference;
use drnet_wgpu::Shape;

fn check_avg(s: Shape, k: u32) {
    let g = gpu();
    let x = uniform(&mut rng(s.numel() as u64 + k as u64), s.numel());
    let want = reference::pool::avg_pool(&x, s, k);
    let input = upload(s, &x, "x");
    let out = poisoned(s, "y");
    run(g, &[&avg_pool(g, (&input).into(), (&out).into(), k, None).unwrap()]).unwrap();
    assert_close(&format!("avg_pool k{k} {s}"), &out.read(g).unwrap(), &want, 1e-5);
}

#[test]
fn avg_pool_network_kernel_sizes_odd_shapes() {
    for k in [3, 5, 15] {
        check_avg(Shape::map(8, 13, 19), k);
        check_avg(Shape::map(5, 9, 31), k);
    }
    // windows wider than the image in one or both axes
    check_avg(Shape::map(4, 7, 40), 15);
    check_avg(Shape::map(3, 6, 5), 15);
    check_avg(Shape::map(1, 1, 1), 3);
    // per depth plane
    check_avg(Shape::new(6, 3, 10, 12), 5);
}

#[test]
fn avg_pool_network_shape() {
    // the vortex branches' input: 128 x 136 x 240 (at 960x544)
    check_avg(Shape::map(128, 136, 240), 15);
}

#[test]
fn avg_pool_into_concat_slice() {
    // rows 30-32 pool 128 channels into their slice of the 704-channel concatenation
    let g = gpu();
    let s = Shape::map(12, 9, 14);
    let x = uniform(&mut rng(7), s.numel());
    let input = upload(s, &x, "x");
    let cat = poisoned(Shape::map(28, 9, 14), "cat");
    let op = avg_pool(g, (&input).into(), cat.slice(16, 12).unwrap(), 5, None).unwrap();
    run(g, &[&op]).unwrap();
    let got = cat.read(g).unwrap();
    let plane = 9 * 14;
    assert_close("slice", &got[16 * plane..], &reference::pool::avg_pool(&x, s, 5), 1e-5);
    assert!(got[..16 * plane].iter().all(|v| v.is_nan()), "wrote outside its slice");
}

/// 3x3 pool of x(y, x) = 3 y + x on a 3x3 image, by hand: the centre averages all nine
/// (mean 4), the corner (0,0) averages {0, 1, 3, 4} = 2, the edge (0,1) averages
/// {0, 1, 2, 3, 4, 5} = 2.5 (count_include_pad=False: zeros would give 8/9 and 15/9).
#[test]
fn avg_pool_hand_computed_borders() {
    let g = gpu();
    let s = Shape::map(1, 3, 3);
    let x: Vec<f32> = (0..9).map(|v| v as f32).collect();
    let input = upload(s, &x, "x");
    let out = poisoned(s, "y");
    run(g, &[&avg_pool(g, (&input).into(), (&out).into(), 3, None).unwrap()]).unwrap();
    let y = out.read(g).unwrap();
    assert!((y[4] - 4.0).abs() < 1e-6 && (y[0] - 2.0).abs() < 1e-6 && (y[1] - 2.5).abs() < 1e-6, "{y:?}");
    assert!((y[8] - 6.0).abs() < 1e-6, "{y:?}");
}

#[test]
fn global_avg_pool_network_shape_and_offsets() {
    let g = gpu();
    for (i, s) in [Shape::map(128, 136, 240), Shape::map(7, 5, 3), Shape::map(3, 1, 1), Shape::map(9, 33, 17)].into_iter().enumerate() {
        let mut r = rng(100 + i as u64);
        // zero-mean data and data with a large common offset (mean ~ 10, spread 1)
        for offset in [0.0f32, 10.0] {
            let x: Vec<f32> = uniform(&mut r, s.numel()).into_iter().map(|v| v + offset).collect();
            let input = upload(s, &x, "x");
            let out = poisoned(s, "y");
            run(g, &[&global_avg_pool(g, (&input).into(), (&out).into()).unwrap()]).unwrap();
            assert_close(&format!("gap {s} +{offset}"), &out.read(g).unwrap(), &reference::pool::global_avg_pool(&x, s), 1e-5);
        }
    }
}

#[test]
fn global_avg_pool_into_slice_hand_computed() {
    // channel c is the constant c + 1 except one pixel set to 1 + c + n: the mean is c + 2
    let g = gpu();
    let s = Shape::map(5, 6, 7);
    let n = (s.h * s.w) as f32;
    let mut x = Vec::new();
    for c in 0..5 {
        let mut p = vec![c as f32 + 1.0; 42];
        p[17] += n;
        x.extend(p);
    }
    let input = upload(s, &x, "x");
    let cat = poisoned(Shape::map(9, 6, 7), "cat");
    run(g, &[&global_avg_pool(g, (&input).into(), cat.slice(4, 5).unwrap()).unwrap()]).unwrap();
    let got = cat.read(g).unwrap();
    for c in 0..5 {
        assert!(got[(4 + c) * 42..][..42].iter().all(|&v| (v - (c as f32 + 2.0)).abs() < 1e-5), "channel {c}");
    }
    assert!(got[..4 * 42].iter().all(|v| v.is_nan()));
    // padding lanes 1..3 of the last group are zero
    let t = cat.read_texels(g).unwrap();
    assert!(t[2 * 42..].iter().all(|v| v[1] == 0.0 && v[2] == 0.0 && v[3] == 0.0));
}

#[test]
fn pool_rejects_bad_arguments() {
    let g = gpu();
    let s = Shape::map(4, 5, 5);
    let x = upload(s, &vec![0.0; s.numel()], "x");
    let y = poisoned(Shape::map(4, 5, 6), "y");
    assert!(avg_pool(g, (&x).into(), (&y).into(), 3, None).is_err());
    let y = poisoned(s, "y");
    assert!(avg_pool(g, (&x).into(), (&y).into(), 4, None).is_err());
    assert!(global_avg_pool(g, (&x).into(), (&x).into()).is_err());
}
