//! Input resizing + normalisation + padding and output cropping (+ resizing) against the CPU
//! reference.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::gpu::Chans;
use drnet_wgpu::ops::image::{crop, normalize_pad, padded_size, CropFrom, CropOutput, ImageUpload, PixelFormat, IMAGENET_MEAN, IMAGENET_STD, PAD_MULTIPLE};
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
            run(g, &[&normalize_pad(g, &img, (h, w), (&out).into(), IMAGENET_MEAN, IMAGENET_STD).unwrap()]).unwrap();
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
    run(g, &[&normalize_pad(g, &img, (1, 2), (&out).into(), IMAGENET_MEAN, IMAGENET_STD).unwrap()]).unwrap();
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
        run(g, &[&crop(g, Chans::new(&t, begin, c).unwrap(), CropFrom::same(h, w), &out).unwrap()]).unwrap();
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
    assert!(normalize_pad(g, &img, (3, 4), (&small).into(), IMAGENET_MEAN, IMAGENET_STD).is_err());
    // resized to 2x4 it fits; to 0 px it does not
    assert!(normalize_pad(g, &img, (2, 4), (&small).into(), IMAGENET_MEAN, IMAGENET_STD).is_ok());
    assert!(normalize_pad(g, &img, (0, 4), (&small).into(), IMAGENET_MEAN, IMAGENET_STD).is_err());
    let t = upload(Shape::map(2, 4, 4), &[0.0; 32], "t");
    let out = CropOutput::new(g, 2, 5, 4).unwrap();
    assert!(crop(g, (&t).into(), CropFrom::same(5, 4), &out).is_err());
    // reading 4x4 of it, resized to the 5x4 output, is fine; reading 5 rows is not
    assert!(crop(g, (&t).into(), CropFrom { fit: (4, 4), gain: 1.0 }, &out).is_ok());
    assert!(crop(g, (&t).into(), CropFrom { fit: (5, 4), gain: 1.0 }, &out).is_err());
}

/// The network at a scale: the image resized (enlarged and shrunk, by factors that do not
/// divide the sizes) before normalising and padding, against the reference resize.
#[test]
fn normalize_pad_resizes() {
    let g = gpu();
    for (i, (h, w, fh, fw)) in [(13u32, 29u32, 20u32, 44u32), (30, 41, 15, 20), (9, 12, 9, 17), (40, 30, 17, 11)].into_iter().enumerate() {
        let (hp, wp) = padded_size(fh, fw, 16);
        let mut r = rng(170 + i as u64);
        let unit = uniform(&mut r, (3 * h * w) as usize).into_iter().map(|v| (v + 1.0) * 0.5).collect::<Vec<f32>>();
        let img = ImageUpload::new(g, w, h, PixelFormat::RgbF32).unwrap();
        img.write_rgb_f32(g, &unit).unwrap();
        let out = poisoned(Shape::map(3, hp, wp), "input");
        run(g, &[&normalize_pad(g, &img, (fh, fw), (&out).into(), IMAGENET_MEAN, IMAGENET_STD).unwrap()]).unwrap();
        let resized = reference::image::resize(&unit, 3, h, w, fh, fw);
        let want = reference::image::normalize_pad(&resized, fh, fw, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
        assert_close(&format!("{h}x{w} resized to {fh}x{fw} -> {hp}x{wp}"), &out.read(g).unwrap(), &want, 1e-5);
    }
}

/// Hand values of the resize: 1 row [0, 3] enlarged to 4 samples is linear interpolation
/// between the pixel centres, clamped at the ends: [0, 0.75, 2.25, 3]; [0, 4, 8, 12] shrunk
/// to 2 samples (r = 2: taps at distance 0.5 and 1.5 weigh 3/4 and 1/4, the one past the
/// edge repeating the end value) is [(0 + 0.75 * (0 + 4) + 0.25 * 8) / 2, ...] = [2.5, 9.5].
#[test]
fn resize_hand_computed() {
    let up = reference::image::resize(&[0.0, 3.0], 1, 1, 2, 1, 4);
    assert_eq!(up, vec![0.0, 0.75, 2.25, 3.0]);
    let down = reference::image::resize(&[0.0, 4.0, 8.0, 12.0], 1, 1, 4, 1, 2);
    assert_eq!(down, vec![2.5, 9.5]);
    let same: Vec<f32> = (0..12).map(|v| v as f32 * 0.37).collect();
    assert_eq!(reference::image::resize(&same, 2, 2, 3, 2, 3), same);
}

/// Cropping a network output back to the image size when the network ran at a scale: the
/// top-left h' x w' resized to h x w and multiplied by the gain, any channel alignment.
#[test]
fn crop_resizes_and_scales() {
    let g = gpu();
    for (c_all, begin, c, fh, fw, h, w, gain) in [(2u32, 0u32, 2u32, 20u32, 30u32, 13u32, 19u32, 0.63f32), (2, 1, 1, 9, 10, 21, 31, 3.1), (7, 1, 5, 16, 16, 11, 7, 1.0)] {
        let (hp, wp) = padded_size(fh, fw, 16);
        let s = Shape::map(c_all, hp, wp);
        let x = uniform(&mut rng(begin as u64 * 5 + fh as u64), s.numel());
        let t = upload(s, &x, "padded");
        let out = CropOutput::new(g, c, h, w).unwrap();
        out.poison(g);
        run(g, &[&crop(g, Chans::new(&t, begin, c).unwrap(), CropFrom { fit: (fh, fw), gain }, &out).unwrap()]).unwrap();
        let plane = (hp * wp) as usize;
        let fitted = reference::image::crop(&x[begin as usize * plane..(begin + c) as usize * plane], s.with_c(c), fh, fw);
        let want: Vec<f32> = fitted
            .chunks((fh * fw) as usize)
            .flat_map(|p| reference::image::resize(p, 1, fh, fw, h, w))
            .map(|v| v * gain)
            .collect();
        assert_close(&format!("crop {s} ch {begin}.. at {fh}x{fw} -> {h}x{w} x {gain}"), &out.read(g).unwrap(), &want, 1e-5);
    }
}
