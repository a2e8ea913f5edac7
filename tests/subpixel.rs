//! Sub-pixel refinement against its CPU reference, on seeded scenes where it matters: a
//! textured slanted plane rendered exactly into both views (so the true disparity is known
//! to the sub-pixel), a textureless band it must leave alone, and a starting disparity off
//! by up to 0.6 px. The padding's disparity holds far-off values and the output starts
//! poisoned, so reading outside the image or leaving a pixel unwritten shows.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::gpu::Chans;
use drnet_wgpu::ops::image::{IMAGENET_MEAN as MEAN, IMAGENET_STD as STD};
use drnet_wgpu::ops::subpixel::{refine, RADIUS};
use drnet_wgpu::reference;
use drnet_wgpu::Shape;
use rand::Rng;

struct Scene {
    left: Vec<f32>,
    right: Vec<f32>,
    truth: Vec<f32>,
    start: Vec<f32>,
    /// rows above this are textureless
    flat_rows: u32,
}

/// A plane d(x) = a + b x seen through a texture T(u, y) of random sinusoids (each channel
/// its own): left(x) = T(x), right(x_r) = T(x_l) with x_r = x_l - d(x_l). The top quarter of
/// the rows is one flat grey (plus noise far below the texture gate).
fn scene(seed: u64, h: u32, w: u32) -> Scene {
    let mut r = rng(seed);
    let waves: Vec<[f32; 4]> = (0..18).map(|_| [r.gen_range(0.15f32..1.2), r.gen_range(-0.3f32..0.3), r.gen_range(0.0f32..std::f32::consts::TAU), r.gen_range(0.02f32..0.08)]).collect();
    let (a, b) = (r.gen_range(6.0f32..9.0), r.gen_range(0.02f32..0.06));
    let flat_rows = h / 4;
    let tex = |u: f32, y: f32, k: usize| -> f32 {
        0.5 + waves.iter().skip(k * 6).take(6).map(|[fu, fy, ph, amp]| amp * (fu * u + fy * y + ph).sin()).sum::<f32>()
    };
    let mut s = Scene { left: Vec::new(), right: Vec::new(), truth: Vec::new(), start: Vec::new(), flat_rows };
    let noise = uniform(&mut r, (h * w) as usize);
    for y in 0..h {
        for x in 0..w {
            let (xf, yf) = (x as f32, y as f32);
            let xl = (xf + a) / (1.0 - b); // the left pixel that lands on right pixel x
            for k in 0..3 {
                if y < flat_rows {
                    s.left.push(0.5 + 1e-4 * noise[(y * w + x) as usize]);
                    s.right.push(0.5);
                } else {
                    s.left.push(tex(xf, yf, k).clamp(0.0, 1.0));
                    s.right.push(tex(xl, yf, k).clamp(0.0, 1.0));
                }
            }
            let d = a + b * xf;
            s.truth.push(d);
            s.start.push(d + 0.6 * noise[(y * w + x) as usize]);
        }
    }
    s
}

/// Runs the GPU refinement on an h x w pair padded to hp x wp (the padding's disparity 1000).
fn run_gpu(s: &Scene, h: u32, w: u32, hp: u32, wp: u32) -> Vec<f32> {
    let g = gpu();
    let pad = |img: &[f32]| reference::image::normalize_pad(img, h, w, hp, wp, MEAN, STD);
    let mut dpad = vec![1000.0f32; (hp * wp) as usize];
    for y in 0..h {
        for x in 0..w {
            dpad[(y * wp + x) as usize] = s.start[(y * w + x) as usize];
        }
    }
    let tl = upload(Shape::map(3, hp, wp), &pad(&s.left), "left");
    let tr = upload(Shape::map(3, hp, wp), &pad(&s.right), "right");
    // disparity in channel 2 of 3, to exercise the channel index
    let mut d3 = vec![-7.0f32; (3 * hp * wp) as usize];
    d3[(2 * hp * wp) as usize..].copy_from_slice(&dpad);
    let td = upload(Shape::map(3, hp, wp), &d3, "disp");
    let out = poisoned(Shape::map(1, hp, wp), "refined");
    let op = refine(g, Chans::channel(&td, 2).unwrap(), (&tl).into(), (&tr).into(), STD, &out, h, w).unwrap();
    run(g, &[&op]).unwrap();
    let full = out.read(g).unwrap();
    (0..h).flat_map(|y| full[(y * wp) as usize..(y * wp + w) as usize].to_vec()).collect()
}

#[test]
fn matches_the_reference() {
    for (i, (h, w, hp, wp)) in [(32u32, 64u32, 32u32, 64u32), (27, 45, 32, 64), (40, 90, 64, 96)].into_iter().enumerate() {
        let s = scene(10 + i as u64, h, w);
        let got = run_gpu(&s, h, w, hp, wp);
        let want = reference::subpixel::refine(&s.start, &s.left, &s.right, h, w);
        assert!(got.iter().all(|v| v.is_finite() && *v < 100.0), "{h}x{w}: unwritten, or padding read");
        // f32 sums against f64: equal to 1e-3 px but for pixels at a gate's threshold
        let off = got.iter().zip(&want).filter(|(a, b)| (*a - *b).abs() > 1e-3).count();
        assert!(off * 200 <= got.len(), "{h}x{w}: {off} of {} pixels differ", got.len());
        let moved = got.iter().zip(&s.start).filter(|(a, b)| (*a - *b).abs() > 1e-4).count();
        assert!(moved * 2 > got.len(), "{h}x{w}: the refinement hardly changed the map ({moved} pixels)");
    }
}

#[test]
fn sharpens_textured_and_keeps_flat() {
    let (h, w) = (48u32, 96u32);
    let s = scene(3, h, w);
    let got = run_gpu(&s, h, w, 64, 96);
    let (mut before, mut after, mut n) = (0.0f64, 0.0f64, 0);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            if y + RADIUS < s.flat_rows {
                // the whole window textureless
                assert_eq!(got[i], s.start[i], "textureless pixel ({x}, {y}) moved");
            } else if y >= s.flat_rows + RADIUS && (8..w - 8).contains(&x) && (4..h - 4).contains(&y) {
                before += (s.start[i] - s.truth[i]).abs() as f64;
                after += (got[i] - s.truth[i]).abs() as f64;
                n += 1;
            }
        }
    }
    let (before, after) = (before / n as f64, after / n as f64);
    assert!(before > 0.2, "the start is too good to prove anything ({before:.3} px)");
    assert!(after < 0.4 * before, "textured error {before:.3} -> {after:.3} px");
}

#[test]
fn rejects_mismatched_shapes() {
    let g = gpu();
    let d = upload(Shape::map(1, 8, 16), &[1.0; 128], "d");
    let img = upload(Shape::map(3, 8, 16), &[0.0; 384], "img");
    let small = upload(Shape::map(3, 8, 8), &[0.0; 192], "small");
    let out = poisoned(Shape::map(1, 8, 16), "out");
    assert!(refine(g, Chans::channel(&d, 0).unwrap(), (&img).into(), (&small).into(), STD, &out, 8, 16).is_err());
    assert!(refine(g, Chans::channel(&d, 0).unwrap(), (&img).into(), (&img).into(), STD, &out, 9, 16).is_err());
    assert!(refine(g, Chans::channel(&d, 0).unwrap(), (&img).into(), (&img).into(), STD, &d, 8, 16).is_err());
    assert!(refine(g, Chans::channel(&d, 0).unwrap(), (&img).into(), (&img).into(), STD, &out, 8, 16).is_ok());
}
