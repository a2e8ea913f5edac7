//! File formats: PFM, KITTI PNG, depth PNG, colour map, occlusion PNG, PLY, atomic writes,
//! image loading.

use drnet_wgpu::io::{self, Camera, FloatMap, PfmImage, PlyFormat};
use drnet_wgpu::Error;
use std::path::Path;

mod common;
use common::TempDir;

/// A 3-wide, 2-high map: row 0 = [1.5, 2.25, inf], row 1 = [10, 0, 200.125].
fn known_map() -> FloatMap {
    FloatMap::new(3, 2, vec![1.5, 2.25, f32::INFINITY, 10.0, 0.0, 200.125]).unwrap()
}

fn raw_pfm(magic: &str, w: usize, h: usize, scale: &str, rows_bottom_up: &[f32], little: bool) -> Vec<u8> {
    let mut b = format!("{magic}\n{w} {h}\n{scale}\n").into_bytes();
    for v in rows_bottom_up {
        b.extend_from_slice(&if little { v.to_le_bytes() } else { v.to_be_bytes() });
    }
    b
}

#[test]
fn pfm_round_trip_keeps_values_order_and_inf() {
    let d = TempDir::new("pfm");
    let m = known_map();
    let p = d.join("d.pfm");
    io::write_pfm_map(&p, &m).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    // header, little-endian scale, then the bottom row first
    assert!(bytes.starts_with(b"Pf\n3 2\n-1\n"));
    let body = &bytes[b"Pf\n3 2\n-1\n".len()..];
    assert_eq!(body.len(), 6 * 4);
    let first = f32::from_le_bytes(body[0..4].try_into().unwrap());
    assert_eq!(first, 10.0, "file rows are stored bottom-up");
    let back = io::read_pfm_map(&p).unwrap();
    assert_eq!(back.width, 3);
    assert_eq!(back.height, 2);
    assert_eq!(back.data[..2], m.data[..2]);
    assert!(back.data[2].is_infinite() && back.data[2] > 0.0);
    assert_eq!(back.data[3..], m.data[3..]);
    assert_eq!(d.names(), vec!["d.pfm".to_string()]);
}

#[test]
fn pfm_reads_both_endiannesses() {
    // image rows top-first: [1, 2], [3, inf]; file rows bottom-up: [3, inf], [1, 2]
    let file_rows = [3.0, f32::INFINITY, 1.0, 2.0];
    for (scale, little) in [("-1.0", true), ("1.0", false), ("-0.5", true), ("2", false)] {
        let img = io::parse_pfm(&raw_pfm("Pf", 2, 2, scale, &file_rows, little)).unwrap();
        assert_eq!((img.width, img.height, img.channels), (2, 2, 1));
        assert_eq!(img.data[..3], [1.0, 2.0, 3.0], "scale {scale}");
        assert_eq!(img.data[3], f32::INFINITY);
    }
}

#[test]
fn pfm_colour_and_map_takes_first_channel() {
    let d = TempDir::new("pfmc");
    let img = PfmImage { width: 2, height: 1, channels: 3, data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0] };
    let p = d.join("c.pfm");
    io::write_pfm(&p, &img).unwrap();
    assert_eq!(io::read_pfm(&p).unwrap(), img);
    assert_eq!(io::read_pfm_map(&p).unwrap().data, vec![1.0, 4.0]);
}

#[test]
fn pfm_bad_files_give_errors() {
    assert!(io::parse_pfm(b"P5\n2 2\n255\n....").unwrap_err().contains("magic"));
    assert!(io::parse_pfm(b"Pf\n2 2\n-1\n\0\0\0\0").unwrap_err().contains("needs 16 bytes"));
    assert!(io::parse_pfm(b"Pf\n2 2\n0\n").is_err());
    let d = TempDir::new("pfmbad");
    let p = d.join("bad.pfm");
    std::fs::write(&p, b"hello").unwrap();
    match io::read_pfm(&p) {
        Err(Error::Image { path, message }) => {
            assert_eq!(path, p);
            assert!(message.contains("PFM"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(io::read_pfm(d.join("missing.pfm")), Err(Error::Io { .. })));
}

#[test]
fn kitti_png_round_trip_quantises_and_marks_invalid() {
    let d = TempDir::new("kitti");
    let m = FloatMap::new(
        4,
        2,
        vec![1.5, 2.0 + 1.0 / 512.0 + 1e-4, f32::INFINITY, 0.0, -3.0, f32::NAN, 200.0, 1.0 / 1024.0],
    )
    .unwrap();
    let p = d.join("k.png");
    io::write_kitti_disparity(&p, &m).unwrap();
    // the raw 16-bit values
    let raw = image::open(&p).unwrap().into_luma16().into_raw();
    assert_eq!(raw, vec![384u16, 513, 0, 0, 0, 0, 51200, 1]);
    let back = io::read_kitti_disparity(&p).unwrap();
    assert_eq!((back.width, back.height), (4, 2));
    assert_eq!(back.data[0], 1.5);
    assert_eq!(back.data[1], 513.0 / 256.0);
    for i in 2..6 {
        assert!(back.data[i].is_infinite(), "pixel {i} is invalid");
    }
    assert_eq!(back.data[6], 200.0);
    assert_eq!(back.data[7], 1.0 / 256.0, "tiny positive disparities stay valid (value 1)");
    // round trip error at most half a quantum for valid pixels
    let q = FloatMap::new(3, 1, vec![0.3, 17.777, 255.99]).unwrap();
    io::write_kitti_disparity(&p, &q).unwrap();
    let qb = io::read_disparity(&p).unwrap();
    for (a, b) in q.data.iter().zip(&qb.data) {
        assert!((a - b).abs() <= 0.5 / 256.0 + 1e-6, "{a} vs {b}");
    }
    assert_eq!(io::kitti_value(1000.0), 65535, "saturates");
}

#[test]
fn kitti_reader_rejects_8bit() {
    let d = TempDir::new("kitti8");
    let p = d.join("g8.png");
    image::GrayImage::from_raw(2, 1, vec![1, 2]).unwrap().save(&p).unwrap();
    match io::read_kitti_disparity(&p) {
        Err(Error::Image { message, .. }) => assert!(message.contains("16-bit"), "{message}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn depth_png_in_millimetres() {
    let d = TempDir::new("depth");
    // focal 100 px, baseline 0.5 m: depth = 50 / d metres
    let cam = Camera::new(100.0, 0.5);
    let disp = FloatMap::new(5, 1, vec![10.0, 0.0, 50.0, f32::INFINITY, 0.5]).unwrap();
    let depth = io::disparity_to_depth(&disp, &cam);
    assert_eq!(depth.data[0], 5.0);
    assert!(depth.data[1].is_infinite());
    assert_eq!(depth.data[2], 1.0);
    assert!(depth.data[3].is_infinite());
    assert_eq!(depth.data[4], 100.0);
    let p = d.join("depth.png");
    io::write_depth_png_mm(&p, &depth).unwrap();
    let raw = image::open(&p).unwrap().into_luma16().into_raw();
    assert_eq!(raw, vec![5000, 0, 1000, 0, 65535], "mm, 0 invalid, saturating at 65535");
    // float depth as PFM
    let pf = d.join("depth.pfm");
    io::write_depth_pfm(&pf, &depth).unwrap();
    let back = io::read_pfm_map(&pf).unwrap();
    assert_eq!(back.data[0], 5.0);
    assert!(back.data[1].is_infinite());
    // doffs (Middlebury): z = f b / (d + doffs)
    let cam2 = Camera { doffs: 10.0, ..cam };
    assert_eq!(cam2.depth(40.0), Some(1.0));
}

#[test]
fn colour_map_range_and_invalid_black() {
    let d = TempDir::new("color");
    let disp = FloatMap::new(4, 1, vec![2.0, 6.0, 10.0, f32::INFINITY]).unwrap();
    let (rgb, range) = io::colorize_disparity(&disp, None);
    assert_eq!(range, (2.0, 10.0), "default range is the valid min..max");
    assert_eq!(&rgb[0..3], &io::TURBO[0]);
    assert_eq!(&rgb[3..6], &io::TURBO[128]);
    assert_eq!(&rgb[6..9], &io::TURBO[255]);
    assert_eq!(&rgb[9..12], &[0, 0, 0], "invalid pixels are black");
    // explicit range clamps
    let (rgb2, range2) = io::colorize_disparity(&disp, Some((0.0, 4.0)));
    assert_eq!(range2, (0.0, 4.0));
    assert_eq!(&rgb2[0..3], &io::TURBO[128]);
    assert_eq!(&rgb2[6..9], &io::TURBO[255]);
    // the PNG holds the same bytes and the writer returns the range
    let p = d.join("c.png");
    assert_eq!(io::write_disparity_color(&p, &disp, None).unwrap(), (2.0, 10.0));
    assert_eq!(image::open(&p).unwrap().into_rgb8().into_raw(), rgb);
    // Turbo: dark low end, dark red high end, bright green in the middle, blue at a quarter
    let lo = io::TURBO[0];
    let hi = io::TURBO[255];
    assert!(lo.iter().all(|&c| c < 60), "{lo:?}");
    assert!(hi[0] > 100 && hi[1] < 40 && hi[2] < 40, "{hi:?}");
    let q = io::TURBO[64];
    assert!(q[2] > 200 && q[0] < 60, "{q:?}");
    let mid = io::TURBO[128];
    assert!(mid[1] > 200);
    // constant map: no division by zero
    let (c, r) = io::colorize_disparity(&FloatMap::filled(2, 1, 7.0), None);
    assert_eq!(r, (7.0, 7.0));
    assert_eq!(&c[0..3], &io::TURBO[0]);
}

#[test]
fn occlusion_png_is_8bit_probability() {
    let d = TempDir::new("occ");
    let p = d.join("occ.png");
    let m = FloatMap::new(5, 1, vec![0.0, 1.0, 0.5, 2.0, f32::NAN]).unwrap();
    io::write_probability_png(&p, &m).unwrap();
    let img = image::open(&p).unwrap();
    assert!(matches!(img, image::DynamicImage::ImageLuma8(_)));
    assert_eq!(img.into_luma8().into_raw(), vec![0, 255, 128, 255, 0]);
}

fn ply_header(bytes: &[u8]) -> (String, &[u8]) {
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    (String::from_utf8(bytes[..end].to_vec()).unwrap(), &bytes[end..])
}

#[test]
fn ply_binary_header_vertex_count_and_coordinates() {
    let d = TempDir::new("ply");
    // 3x2, two invalid pixels (0 and inf): 4 vertices
    let disp = FloatMap::new(3, 2, vec![10.0, 0.0, 20.0, f32::INFINITY, 5.0, 10.0]).unwrap();
    let mut color = io::RgbImage::filled(3, 2, [1.0, 0.5, 0.0]);
    color.data[0] = 0.0; // pixel (0,0) is (0, 128, 0)
    let cam = Camera::new(100.0, 0.1); // z = 10 / d
    let p = d.join("cloud.ply");
    let n = io::write_point_cloud_ply(&p, &disp, Some(&color), &cam, PlyFormat::BinaryLittleEndian).unwrap();
    assert_eq!(n, 4);
    let bytes = std::fs::read(&p).unwrap();
    let (header, body) = ply_header(&bytes);
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"), "{header}");
    assert!(header.contains("element vertex 4\n"));
    for prop in ["float x", "float y", "float z", "uchar red", "uchar green", "uchar blue"] {
        assert!(header.contains(&format!("property {prop}\n")), "{prop}");
    }
    assert_eq!(body.len(), 4 * 15);
    let f = |o: usize| f32::from_le_bytes(body[o..o + 4].try_into().unwrap());
    // first vertex: pixel (0, 0), d = 10 -> z = 1; principal point (1, 0.5)
    assert_eq!(f(8), 1.0);
    assert_eq!(f(0), (0.0 - 1.0) * 1.0 / 100.0);
    assert_eq!(f(4), (0.0 - 0.5) * 1.0 / 100.0);
    assert_eq!(&body[12..15], &[0, 128, 0]);
    // second vertex: pixel (2, 0), d = 20 -> z = 0.5
    assert_eq!(f(15 + 8), 0.5);
    assert_eq!(f(15), (2.0 - 1.0) * 0.5 / 100.0);
    assert_eq!(&body[15 + 12..15 + 15], &[255, 128, 0]);
}

#[test]
fn ply_ascii_without_colour_and_principal_point() {
    let d = TempDir::new("plya");
    let disp = FloatMap::new(2, 1, vec![4.0, 0.0]).unwrap();
    let cam = Camera { cx: Some(0.0), cy: Some(0.0), ..Camera::new(2.0, 1.0) };
    let p = d.join("a.ply");
    assert_eq!(io::write_point_cloud_ply(&p, &disp, None, &cam, PlyFormat::Ascii).unwrap(), 1);
    let text = std::fs::read_to_string(&p).unwrap();
    let (header, body) = text.split_once("end_header\n").unwrap();
    assert!(header.contains("format ascii 1.0\n"));
    assert!(header.contains("element vertex 1\n"));
    assert!(!header.contains("red"));
    assert_eq!(body, "0 0 0.5\n");
    // colour of the wrong size is an error, and nothing is written
    let bad = io::RgbImage::filled(1, 1, [0.0; 3]);
    let q = d.join("b.ply");
    assert!(io::write_point_cloud_ply(&q, &disp, Some(&bad), &cam, PlyFormat::Ascii).is_err());
    assert!(!q.exists());
}

#[test]
fn atomic_write_leaves_no_temp_file() {
    let d = TempDir::new("atomic");
    let p = d.join("out.bin");
    io::write_atomic(&p, |w| {
        use std::io::Write;
        w.write_all(b"hello")
    })
    .unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), b"hello");
    // replacing an existing file
    io::write_bytes_atomic(&p, b"world").unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), b"world");
    io::write_kitti_disparity(d.join("k.png"), &known_map()).unwrap();
    io::write_pfm_map(d.join("k.pfm"), &known_map()).unwrap();
    assert_eq!(d.names(), vec!["k.pfm", "k.png", "out.bin"]);
}

#[test]
fn failed_writes_give_errors_and_leave_nothing() {
    let d = TempDir::new("fail");
    // a writer that fails half-way: no temp file, the old file untouched
    let p = d.join("keep.bin");
    std::fs::write(&p, b"old").unwrap();
    let r = io::write_atomic(&p, |w| {
        use std::io::Write;
        w.write_all(b"partial")?;
        Err(std::io::Error::other("disk on fire"))
    });
    match r {
        Err(Error::Io { path, source }) => {
            assert_eq!(path, p);
            assert!(source.to_string().contains("disk on fire"));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(std::fs::read(&p).unwrap(), b"old");
    assert_eq!(d.names(), vec!["keep.bin"]);

    // an output folder that cannot be written: its "folder" is a regular file
    let blocker = d.join("not_a_dir");
    std::fs::write(&blocker, b"x").unwrap();
    let target = blocker.join("d.png");
    match io::write_kitti_disparity(&target, &known_map()) {
        Err(Error::Io { path, .. }) => assert_eq!(path, target),
        other => panic!("{other:?}"),
    }
    // a folder that does not exist
    let missing = d.join("nope").join("d.pfm");
    let e = io::write_pfm_map(&missing, &known_map()).unwrap_err();
    assert!(e.to_string().contains("nope"), "{e}");
    assert!(!d.join("nope").exists());
    assert_eq!(d.names(), vec!["keep.bin", "not_a_dir"]);

    // a read-only folder (only meaningful when not running with root privileges)
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let ro = d.join("ro");
        std::fs::create_dir(&ro).unwrap();
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
        let probe_ok = std::fs::write(ro.join("probe"), b"").is_ok();
        if !probe_ok {
            assert!(io::write_depth_png_mm(ro.join("z.png"), &known_map()).is_err());
            assert_eq!(std::fs::read_dir(&ro).unwrap().count(), 0);
        }
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
}

#[test]
fn load_rgb_8_16_bit_grey_rgba() {
    let d = TempDir::new("img");
    // 8-bit RGB
    let p8 = d.join("rgb8.png");
    image::RgbImage::from_raw(2, 1, vec![0, 128, 255, 10, 20, 30]).unwrap().save(&p8).unwrap();
    let a = io::load_rgb(&p8).unwrap();
    assert_eq!((a.width, a.height), (2, 1));
    assert_eq!(a.data, vec![0.0, 128.0 / 255.0, 1.0, 10.0 / 255.0, 20.0 / 255.0, 30.0 / 255.0]);
    // 16-bit grey replicated
    let pg = d.join("g16.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(1, 2, vec![65535, 32768]).unwrap().save(&pg).unwrap();
    let g = io::load_rgb(&pg).unwrap();
    assert_eq!((g.width, g.height), (1, 2));
    assert_eq!(g.data[..3], [1.0, 1.0, 1.0]);
    assert_eq!(g.pixel(0, 1), [32768.0 / 65535.0; 3]);
    // RGBA: alpha dropped
    let pa = d.join("rgba.png");
    image::RgbaImage::from_raw(1, 1, vec![255, 0, 51, 7]).unwrap().save(&pa).unwrap();
    assert_eq!(io::load_rgb(&pa).unwrap().data, vec![1.0, 0.0, 0.2]);
    // 16-bit RGB
    let p16 = d.join("rgb16.png");
    image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_raw(1, 1, vec![0, 65535, 13107]).unwrap().save(&p16).unwrap();
    assert_eq!(io::load_rgb(&p16).unwrap().data, vec![0.0, 1.0, 0.2]);
    // JPEG (lossy: a flat grey stays close)
    let pj = d.join("g.jpg");
    image::RgbImage::from_pixel(8, 8, image::Rgb([100, 100, 100])).save(&pj).unwrap();
    let j = io::load_rgb(&pj).unwrap();
    assert_eq!((j.width, j.height), (8, 8));
    assert!(j.data.iter().all(|v| (v - 100.0 / 255.0).abs() < 0.02));
    // the same image through the byte constructor
    assert_eq!(io::RgbImage::from_rgb8(2, 1, &[0, 128, 255, 10, 20, 30]).unwrap(), a);
    // planar copy
    assert_eq!(a.to_planar(), vec![0.0, 10.0 / 255.0, 128.0 / 255.0, 20.0 / 255.0, 1.0, 30.0 / 255.0]);
}

#[test]
fn load_rgb_errors_name_the_file() {
    let d = TempDir::new("imgerr");
    let missing = d.join("missing.png");
    match io::load_rgb(&missing) {
        Err(e @ Error::Io { .. }) => assert!(e.to_string().contains("missing.png"), "{e}"),
        other => panic!("{other:?}"),
    }
    let junk = d.join("junk.png");
    std::fs::write(&junk, b"this is not an image").unwrap();
    match io::load_rgb(&junk) {
        Err(Error::Image { path, .. }) => assert_eq!(path, junk),
        other => panic!("{other:?}"),
    }
    let trunc = d.join("trunc.png");
    let full = d.join("full.png");
    image::RgbImage::from_pixel(16, 16, image::Rgb([1, 2, 3])).save(&full).unwrap();
    let bytes = std::fs::read(&full).unwrap();
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
    assert!(matches!(io::load_rgb(&trunc), Err(Error::Image { .. })));
    let _ = d.path();
}

#[test]
fn size_check_gives_both_sizes() {
    let l = io::RgbImage::filled(4, 3, [0.0; 3]);
    let r = io::RgbImage::filled(2, 3, [0.0; 3]);
    io::check_same_size(Path::new("l.png"), &l, Path::new("r.png"), &l).unwrap();
    let e = io::check_same_size(Path::new("l.png"), &l, Path::new("r.png"), &r).unwrap_err();
    let m = e.to_string();
    assert!(m.contains("4x3") && m.contains("2x3") && m.contains("l.png") && m.contains("r.png"), "{m}");
}

#[test]
fn gray_mask_loading() {
    let d = TempDir::new("mask");
    let p = d.join("mask0nocc.png");
    image::GrayImage::from_raw(3, 1, vec![255, 128, 0]).unwrap().save(&p).unwrap();
    assert_eq!(io::load_gray8(&p).unwrap(), (3, 1, vec![255, 128, 0]));
    let c = d.join("c.png");
    image::RgbImage::from_raw(1, 1, vec![1, 2, 3]).unwrap().save(&c).unwrap();
    assert!(io::load_gray8(&c).is_err());
}
