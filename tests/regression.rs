//! Fused disparity regression against the CPU reference (which materialises the volume),
//! and hand-computed cases.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::ops::regression::{regression, Regression};
use drnet_wgpu::reference;
use drnet_wgpu::Shape;

const SOFT: Regression = Regression::SoftArgmax;

fn check_with(s: Shape, maxdisp: u32, h: u32, w: u32, amplitude: f32, how: Regression) {
    let g = gpu();
    let cost: Vec<f32> = uniform(&mut rng(s.numel() as u64 ^ 0xd15), s.numel()).into_iter().map(|v| v * amplitude).collect();
    let want = reference::regression::regression(&cost, s, maxdisp, h, w, how);
    let input = upload(s, &cost, "cost");
    let out = poisoned(Shape::map(s.c, h, w), "disp");
    run(g, &[&regression(g, (&input).into(), (&out).into(), maxdisp, how).unwrap()]).unwrap();
    assert_close(&format!("regression ({how}) {s} -> {maxdisp}x{h}x{w} (x{amplitude})"), &out.read(g).unwrap(), &want, 1e-5);
}

fn check(s: Shape, maxdisp: u32, h: u32, w: u32, amplitude: f32) {
    check_with(s, maxdisp, h, w, amplitude, SOFT);
}

#[test]
fn network_ratio_x4() {
    // the network: 2 channels, P = maxdisp / 4, H = 4h, W = 4w; soft and peaky costs
    for amp in [1.0, 10.0] {
        check(Shape::new(2, 6, 5, 7), 24, 20, 28, amp);
    }
    check(Shape::new(2, 48, 6, 9), 192, 24, 36, 4.0);
}

#[test]
fn other_sizes_and_channel_counts() {
    // ratios that are not 4, odd output sizes, several channel groups, one plane / one row
    check(Shape::new(5, 5, 3, 7), 16, 10, 17, 3.0);
    check(Shape::new(1, 3, 4, 4), 12, 13, 9, 2.0);
    check(Shape::new(3, 1, 2, 3), 8, 8, 12, 1.0);
    check(Shape::new(2, 4, 1, 5), 16, 3, 20, 2.0);
}

/// Uniform cost: every disparity is equally likely, the expectation is (N - 1) / 2.
#[test]
fn uniform_cost_gives_middle() {
    let g = gpu();
    let s = Shape::new(2, 48, 3, 5);
    let input = upload(s, &vec![0.7; s.numel()], "cost");
    let out = poisoned(Shape::map(2, 12, 20), "disp");
    run(g, &[&regression(g, (&input).into(), (&out).into(), 192, SOFT).unwrap()]).unwrap();
    for v in out.read(g).unwrap() {
        assert!((v - 95.5).abs() < 1e-3, "{v}");
    }
}

/// One clear minimum: channel 0 has cost -100 at plane 3 (0 elsewhere), channel 1 at plane 0.
/// At x4 in D, sample i reads src = (i + 0.5) / 4 - 0.5: plane 3 is weighted 0.875 by i = 13
/// and i = 14, 0.625 by 12 and 15, 0.375 by 11 and 16, 0.125 by 10 and 17. -cost is
/// symmetric about 13.5 and the rest weigh e^-87.5: disparity 13.5. For plane 0 (src
/// clamped at 0 for i = 0 and 1): -cost = 100, 100, 87.5, 62.5, 37.5, 12.5 at i = 0..5, so
/// the expectation is sum_i i e^(a_i - 100) / sum_i e^(a_i - 100), about 0.5 + e^-12.5.
#[test]
fn clear_minimum_hand_computed() {
    let g = gpu();
    let (p, h, w) = (8u32, 2u32, 3u32);
    let s = Shape::new(2, p, h, w);
    let hw = (h * w) as usize;
    let mut cost = vec![0.0f32; s.numel()];
    cost[3 * hw..4 * hw].fill(-100.0);
    cost[(p as usize) * hw..(p as usize + 1) * hw].fill(-100.0);
    let input = upload(s, &cost, "cost");
    let out = poisoned(Shape::map(2, 4 * h, 4 * w), "disp");
    run(g, &[&regression(g, (&input).into(), (&out).into(), 4 * p, SOFT).unwrap()]).unwrap();
    let got = out.read(g).unwrap();
    let n = (16 * h * w) as usize;
    let a = [100.0f64, 100.0, 87.5, 62.5, 37.5, 12.5];
    let num: f64 = a.iter().enumerate().map(|(i, v)| i as f64 * (v - 100.0).exp()).sum();
    let den: f64 = a.iter().map(|v| (v - 100.0).exp()).sum::<f64>() + (32 - 6) as f64 * (-100.0f64).exp();
    let ch1 = num / den;
    for (i, v) in got.iter().enumerate() {
        if i < n {
            assert!((v - 13.5).abs() < 1e-4, "channel 0 pixel {i}: {v}");
        } else {
            assert!((*v as f64 - ch1).abs() < 1e-7, "channel 1 pixel {}: {v} vs {ch1}", i - n);
        }
    }
    // the reference agrees with the hand values
    let r = reference::regression::regression(&cost, s, 4 * p, 4 * h, 4 * w, SOFT);
    assert!((r[0] - 13.5).abs() < 1e-5 && (r[n] as f64 - ch1).abs() < 1e-7);
}

#[test]
fn into_slice_and_rejects_bad_shapes() {
    let g = gpu();
    let s = Shape::new(2, 4, 3, 4);
    let cost = uniform(&mut rng(3), s.numel());
    let input = upload(s, &cost, "cost");
    // output: channels 4..6 of a 6-channel map
    let out = poisoned(Shape::map(6, 12, 16), "cat");
    run(g, &[&regression(g, (&input).into(), out.slice(4, 2).unwrap(), 16, SOFT).unwrap()]).unwrap();
    let got = out.read(g).unwrap();
    let plane = 12 * 16;
    assert_close("slice", &got[4 * plane..], &reference::regression::regression(&cost, s, 16, 12, 16, SOFT), 1e-5);
    assert!(got[..4 * plane].iter().all(|v| v.is_nan()));
    let bad = poisoned(Shape::map(3, 12, 16), "bad");
    assert!(regression(g, (&input).into(), (&bad).into(), 16, SOFT).is_err());
    assert!(regression(g, (&input).into(), out.slice(4, 2).unwrap(), 0, SOFT).is_err());
}

#[test]
fn mode_window_matches_reference() {
    // the network's ratio with soft and peaky costs, other ratios, several channel groups
    // (each channel has its own mode), windows from one sample to wider than the range
    for (radius, amp) in [(4, 1.0), (4, 10.0), (0, 3.0), (1, 3.0), (8, 4.0), (100, 2.0)] {
        let how = Regression::ModeWindow { radius };
        check_with(Shape::new(2, 6, 5, 7), 24, 20, 28, amp, how);
    }
    let how = Regression::ModeWindow { radius: 4 };
    check_with(Shape::new(2, 48, 6, 9), 192, 24, 36, 4.0, how);
    check_with(Shape::new(5, 5, 3, 7), 16, 10, 17, 3.0, how);
    check_with(Shape::new(3, 1, 2, 3), 8, 8, 12, 1.0, how);
}

/// Two minima, -100 at plane 3 and -99 at plane 6 (0 elsewhere), P = 8, N = 32. The samples
/// near plane 3 (i = 10..17) have -cost 12.5, 37.5, 62.5, 87.5, 87.5, 62.5, 37.5, 12.5, symmetric
/// about 13.5; those near plane 6 (i = 22..29) the same times 0.99, about 25.5. Soft-argmax
/// mixes the peaks (weight e^-0.875 for the second); the mode window (mode i = 13, the first
/// of the tie; radius 4: i = 9..17) keeps the first: 13.5 up to e^-75.
#[test]
fn mode_window_picks_one_peak_hand_computed() {
    let g = gpu();
    let (p, h, w) = (8u32, 2u32, 3u32);
    let s = Shape::new(1, p, h, w);
    let hw = (h * w) as usize;
    let mut cost = vec![0.0f32; s.numel()];
    cost[3 * hw..4 * hw].fill(-100.0);
    cost[6 * hw..7 * hw].fill(-99.0);
    let input = upload(s, &cost, "cost");
    let run = |how| {
        let out = poisoned(Shape::map(1, 4 * h, 4 * w), "disp");
        run(g, &[&regression(g, (&input).into(), (&out).into(), 4 * p, how).unwrap()]).unwrap();
        out.read(g).unwrap()
    };
    let a = [12.5f64, 37.5, 62.5, 87.5, 87.5, 62.5, 37.5, 12.5];
    let (mut num, mut den) = (0.0, 0.0);
    for (j, v) in a.iter().enumerate() {
        for (scale, i0) in [(1.0, 10.0), (0.99, 22.0)] {
            let e = (scale * v - 87.5f64).exp();
            num += (i0 + j as f64) * e;
            den += e;
        }
    }
    den += (32 - 16) as f64 * (-87.5f64).exp();
    let soft = num / den;
    assert!(soft > 17.0 && soft < 18.0, "{soft}");
    for v in run(SOFT) {
        assert!((v as f64 - soft).abs() < 1e-4, "soft-argmax {v} vs {soft}");
    }
    let how = Regression::ModeWindow { radius: 4 };
    for v in run(how) {
        assert!((v - 13.5).abs() < 1e-4, "mode window {v}");
    }
    let r = reference::regression::regression(&cost, s, 4 * p, 4 * h, 4 * w, how);
    assert!(r.iter().all(|v| (v - 13.5).abs() < 1e-5), "{:?}", &r[..4]);
}

/// The confidence (the full softmax's mass within about CONFIDENCE_RADIUS px of the answer)
/// beside each answer, both regressions, against the reference, over the network's ratio and
/// odd sizes; both outputs start as NaN, so an unwritten one fails.
#[test]
fn confidence_equals_the_reference() {
    use drnet_wgpu::ops::regression::{regression_with_confidence, CONFIDENCE_RADIUS};
    let g = gpu();
    for (s, maxdisp, h, w, amp) in [
        (Shape::new(2, 6, 5, 7), 24u32, 20u32, 28u32, 1.0f32),
        (Shape::new(2, 6, 5, 7), 24, 20, 28, 10.0),
        (Shape::new(5, 5, 3, 7), 16, 10, 17, 3.0),
        (Shape::new(2, 48, 6, 9), 192, 24, 36, 4.0),
    ] {
        for how in [SOFT, Regression::ModeWindow { radius: 4 }] {
            let cost: Vec<f32> = uniform(&mut rng(s.numel() as u64 ^ 0xc0f), s.numel()).into_iter().map(|v| v * amp).collect();
            let (want_d, want_c) = reference::regression::regression_with_confidence(&cost, s, maxdisp, h, w, how, CONFIDENCE_RADIUS);
            let input = upload(s, &cost, "cost");
            let (disp, conf) = (poisoned(Shape::map(s.c, h, w), "disp"), poisoned(Shape::map(s.c, h, w), "confidence"));
            let op = regression_with_confidence(g, (&input).into(), (&disp).into(), (&conf).into(), maxdisp, how, CONFIDENCE_RADIUS).unwrap();
            run(g, &[&op]).unwrap();
            let what = format!("regression ({how}) {s} -> {maxdisp}x{h}x{w} (x{amp})");
            assert_close(&format!("{what}: disparity"), &disp.read(g).unwrap(), &want_d, 1e-5);
            let got = conf.read(g).unwrap();
            assert!(got.iter().all(|c| (0.0..=1.0 + 1e-6).contains(c)), "{what}: confidence outside [0, 1]");
            assert_close(&format!("{what}: confidence"), &got, &want_c, 1e-5);
        }
    }
}

/// Hand-computed: a flat cost gives every one of N disparities 1/N and the answer (N - 1) / 2
/// = 11.5 for N = 24: the samples 10..=13 lie within 1.5 px of it (weight 1), 9 and 14 at 2.5
/// (weight 0), so the confidence is 4/24. One clear minimum gives about 1.
#[test]
fn confidence_hand_computed() {
    use drnet_wgpu::ops::regression::{regression_with_confidence, CONFIDENCE_RADIUS};
    let g = gpu();
    let (p, h, w) = (6u32, 2u32, 3u32);
    let s = Shape::new(2, p, h, w);
    let hw = (h * w) as usize;
    let mut cost = vec![0.3f32; s.numel()];
    // channel 1: a clear minimum at plane 3
    cost[(p as usize + 3) * hw..(p as usize + 4) * hw].fill(-100.0);
    let input = upload(s, &cost, "cost");
    let (disp, conf) = (poisoned(Shape::map(2, 4 * h, 4 * w), "disp"), poisoned(Shape::map(2, 4 * h, 4 * w), "confidence"));
    let op = regression_with_confidence(g, (&input).into(), (&disp).into(), (&conf).into(), 4 * p, SOFT, CONFIDENCE_RADIUS).unwrap();
    run(g, &[&op]).unwrap();
    let (d, c) = (disp.read(g).unwrap(), conf.read(g).unwrap());
    let n = (16 * h * w) as usize;
    for i in 0..n {
        assert!((d[i] - 11.5).abs() < 1e-4 && (c[i] - 4.0 / 24.0).abs() < 1e-5, "flat: disparity {} confidence {}", d[i], c[i]);
        assert!((d[n + i] - 13.5).abs() < 1e-3 && c[n + i] > 0.999, "clear minimum: disparity {} confidence {}", d[n + i], c[n + i]);
    }
}
