//! Joint weighted median filter against its CPU reference (the definition, by sorting), on
//! seeded scenes where the median matters: two colours with their own disparities whose
//! border the disparity crosses, plus noise; samples outside the image must be dropped (the
//! padding holds far-off values) and every output pixel written.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::gpu::Chans;
use drnet_wgpu::ops::image::{IMAGENET_MEAN as MEAN, IMAGENET_STD as STD};
use drnet_wgpu::ops::median::{weighted_median, MedianFilter, BRACKET};
use drnet_wgpu::reference;
use drnet_wgpu::Shape;

/// (interleaved RGB in [0, 1], disparity): a disc of one colour and disparity 30 on a
/// background of another at disparity 8, noisy colours; the disparity's disc is shifted
/// 3 px right of the colour's (the spill the filter removes) and carries noise of +-2 px.
fn scene(seed: u64, h: u32, w: u32) -> (Vec<f32>, Vec<f32>) {
    let mut r = rng(seed);
    let noise = uniform(&mut r, (4 * h * w) as usize);
    let (cy, cx, rad) = (h as f32 * 0.5, w as f32 * 0.45, h.min(w) as f32 * 0.3);
    let inside = |x: f32, y: f32| (x - cx).powi(2) + (y - cy).powi(2) < rad * rad;
    let mut rgb = Vec::with_capacity((3 * h * w) as usize);
    let mut disp = Vec::with_capacity((h * w) as usize);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let fg = inside(x as f32, y as f32);
            let base = if fg { [0.8, 0.3, 0.2] } else { [0.2, 0.5, 0.7] };
            for k in 0..3 {
                rgb.push((base[k] + 0.03 * noise[4 * i + k]).clamp(0.0, 1.0));
            }
            let d = if inside(x as f32 - 3.0, y as f32) { 30.0 } else { 8.0 };
            disp.push(d + 2.0 * noise[4 * i + 3]);
        }
    }
    (rgb, disp)
}

/// Runs the GPU filter on an h x w pair padded to hp x wp (the padding's disparity 1000).
fn run_gpu(rgb: &[f32], disp: &[f32], h: u32, w: u32, hp: u32, wp: u32, filter: MedianFilter) -> Vec<f32> {
    let g = gpu();
    let guide = reference::image::normalize_pad(rgb, h, w, hp, wp, MEAN, STD);
    let mut dpad = vec![1000.0f32; (hp * wp) as usize];
    for y in 0..h {
        for x in 0..w {
            dpad[(y * wp + x) as usize] = disp[(y * w + x) as usize];
        }
    }
    let tg = upload(Shape::map(3, hp, wp), &guide, "guide");
    let td = upload(Shape::map(1, hp, wp), &dpad, "disp");
    let out = poisoned(Shape::map(1, hp, wp), "filtered");
    let op = weighted_median(g, Chans::channel(&td, 0).unwrap(), (&tg).into(), STD, &out, h, w, filter).unwrap();
    run(g, &[&op]).unwrap();
    reference::image::crop(&out.read(g).unwrap(), out.shape, h, w)
}

#[test]
fn matches_the_reference() {
    for (i, (h, w, hp, wp, radius)) in [(24u32, 40u32, 32u32, 64u32, 10u32), (17, 23, 32, 32, 4), (9, 50, 32, 64, 1), (40, 33, 64, 64, 13)].into_iter().enumerate() {
        let f = MedianFilter::new(radius).unwrap();
        let (rgb, disp) = scene(100 + i as u64, h, w);
        let got = run_gpu(&rgb, &disp, h, w, hp, wp, f);
        let want = reference::median::weighted_median(&disp, &rgb, h, w, f);
        assert!(got.iter().all(|v| v.is_finite() && *v < 100.0), "{f} {h}x{w}: unwritten, or padding sampled");
        // equal up to the bisection's bracket; a weight sum within rounding of the half may
        // pick the neighbouring sample instead: allowed on a few pixels only
        let off = got.iter().zip(&want).filter(|(a, b)| (*a - *b).abs() > BRACKET).count();
        assert!(off * 200 <= got.len(), "{f} {h}x{w}: {off} of {} pixels differ", got.len());
        // the filter changed something (the scene has a 3 px spill to remove)
        let moved = got.iter().zip(&disp).filter(|(a, b)| (*a - *b).abs() > 1e-6).count();
        assert!(moved * 4 > got.len(), "{f} {h}x{w}: the filter hardly changed the map ({moved} pixels)");
    }
}

#[test]
fn removes_the_spill_and_keeps_the_edge() {
    // the filtered disparity follows the colour outline again (in the band around it)
    let (h, w) = (48u32, 64u32);
    let (rgb, disp) = scene(7, h, w);
    let f = MedianFilter::new(6).unwrap();
    let got = run_gpu(&rgb, &disp, h, w, 64, 64, f);
    let (cy, cx, rad) = (h as f32 * 0.5, w as f32 * 0.45, h.min(w) as f32 * 0.3);
    let (mut wrong_before, mut wrong_after, mut n) = (0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let r = ((x as f32 - cx).powi(2) + (y as f32 - cy).powi(2)).sqrt();
            if (r - rad).abs() > 4.0 {
                continue; // only the band around the outline
            }
            let truth = if r < rad { 30.0 } else { 8.0 };
            let i = (y * w + x) as usize;
            n += 1;
            wrong_before += ((disp[i] - truth).abs() > 5.0) as u32;
            wrong_after += ((got[i] - truth).abs() > 5.0) as u32;
        }
    }
    assert!(wrong_before * 10 > n, "the scene has no spill ({wrong_before} of {n})");
    assert!(wrong_after * 4 < wrong_before, "spill left: {wrong_after} of {n} wrong after, {wrong_before} before");
}

#[test]
fn settings() {
    assert!(MedianFilter::new(0).is_err());
    assert!(MedianFilter::new(65).is_err());
    let f = MedianFilter::new(10).unwrap();
    assert_eq!((f.step(), f.n()), (2, 5));
    let f = MedianFilter::new(3).unwrap();
    assert_eq!((f.step(), f.n()), (1, 3));
    let f = MedianFilter::new(13).unwrap();
    assert_eq!((f.step(), f.n()), (3, 4));
}
