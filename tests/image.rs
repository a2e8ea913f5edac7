//! Input normalisation + padding and output cropping against the CPU reference.

mod common;
use common::*;
use drnet_wgpu::ops::elementwise::Chans;
use drnet_wgpu::ops::image::{crop, normalize_pad, padded_size, CropOutput, ImageUpload, PixelFormat, IMAGENET_MEAN, IMAGENET_STD, PAD_MULTIPLE};
use drnet_wgpu::reference;
use drnet_wgpu::Shape;
use rand::Rng;

#[test]
fn padded_sizes() {
    assert_eq!(padded_size(540, 960, PAD_MULTIPLE), (544, 960));
    assert_eq!(padded_size(375, 1242, 32), (384, 1248));
    assert_eq!(padded_size(64, 32, 32), (64, 32));
}

#[test]
fn normalize_pad_u8_and_f32() {
    let g = gpu();
    for (i, (h, w, m)) in [(13u32, 29u32, 32u32), (32, 64, 32), (7, 5, 8), (1, 1, 32), (45, 70, 16)].into_iter().enumerate() {
        let (hp, wp) = padded_size(h, w, m);
        let mut r = rng(70 + i as u64);
        let bytes: Vec<u8> = (0..3 * h * w).map(|_| r.gen()).collect();
        let unit = uniform(&mut r, (3 * h * w) as usize).into_iter().map(|v| (v + 1.0) * 0.5).collect::<Vec<f32>>();
        for (fmt, vals) in [(PixelFormat::Rgb8, reference::image::u8_to_unit(&bytes)), (PixelFormat::RgbF32, unit.clone())] {
            let img = ImageUpload::new(g, w, h, fmt).unwrap();
            match fmt {
                PixelFormat::Rgb8 => img.write_rgb8(g, &bytes).unwrap(),
                PixelFormat::RgbF32 => img.write_rgb_f32(g, &unit).unwrap(),
            }
            let out = poisoned(Shape::map(3, hp, wp), "input");
            g.run(&[&normalize_pad(g, &img, (&out).into(), IMAGENET_MEAN, IMAGENET_STD).unwrap()]).unwrap();
            let want = reference::image::normalize_pad(&vals, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
            assert_close(&format!("{fmt:?} {h}x{w} -> {hp}x{wp}"), &out.read(g).unwrap(), &want, 1e-5);
            assert!(out.read_texels(g).unwrap().iter().all(|t| t[3] == 0.0), "lane 3 not zero");
        }
    }
}

/// Hand values: a 1x2 image of bytes (255, 0, 51) and (0, 255, 102), padded to 2x3: red
/// of pixel 0 is (1 - 0.485) / 0.229, blue of pixel 1 is (0.4 - 0.406) / 0.225; the padded
/// column and row repeat pixel 1 and row 0.
#[test]
fn normalize_pad_hand_computed() {
    let g = gpu();
    let img = ImageUpload::new(g, 2, 1, PixelFormat::Rgb8).unwrap();
    img.write_rgb8(g, &[255, 0, 51, 0, 255, 102]).unwrap();
    let out = poisoned(Shape::map(3, 2, 3), "input");
    g.run(&[&normalize_pad(g, &img, (&out).into(), IMAGENET_MEAN, IMAGENET_STD).unwrap()]).unwrap();
    let v = out.read(g).unwrap();
    let red0 = (1.0 - 0.485) / 0.229;
    let blue1 = (0.4 - 0.406) / 0.225;
    assert!((v[0] - red0).abs() < 1e-5, "{}", v[0]);
    let blue = &v[12..18];
    for (i, b) in blue.iter().enumerate() {
        let want = if i % 3 == 0 { (0.2 - 0.406) / 0.225 } else { blue1 };
        assert!((b - want).abs() < 1e-5, "blue {i}: {b} vs {want}");
    }
}

#[test]
fn crop_to_image_size() {
    let g = gpu();
    // a 2-channel padded map (d3) -> both channels, channel 1 alone (unaligned), and 5 of 7
    for (c_all, begin, c, h, w, hp, wp) in [(2u32, 0u32, 2u32, 13u32, 29u32, 32u32, 32u32), (2, 1, 1, 20, 30, 32, 32), (7, 1, 5, 9, 10, 16, 16), (1, 0, 1, 16, 16, 16, 16)] {
        let s = Shape::map(c_all, hp, wp);
        let x = uniform(&mut rng(begin as u64 * 7 + h as u64), s.numel());
        let t = upload(s, &x, "padded");
        let out = CropOutput::new(g, c, h, w).unwrap();
        out.poison(g);
        g.run(&[&crop(g, Chans::new(&t, begin, c).unwrap(), &out).unwrap()]).unwrap();
        let plane = (hp * wp) as usize;
        let want = reference::image::crop(&x[begin as usize * plane..(begin + c) as usize * plane], s.with_c(c), h, w);
        assert_close(&format!("crop {s} ch {begin}.. -> {h}x{w}"), &out.read(g).unwrap(), &want, 1e-5);
    }
}

#[test]
fn rejects_bad_arguments() {
    let g = gpu();
    let img = ImageUpload::new(g, 4, 3, PixelFormat::Rgb8).unwrap();
    assert!(img.write_rgb8(g, &[0; 35]).is_err());
    assert!(img.write_rgb_f32(g, &[0.0; 36]).is_err());
    let small = poisoned(Shape::map(3, 2, 4), "small");
    assert!(normalize_pad(g, &img, (&small).into(), IMAGENET_MEAN, IMAGENET_STD).is_err());
    let t = upload(Shape::map(2, 4, 4), &[0.0; 32], "t");
    let out = CropOutput::new(g, 2, 5, 4).unwrap();
    assert!(crop(g, (&t).into(), &out).is_err());
}
