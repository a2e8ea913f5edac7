//! Hostile input, kept in CI: seeded mutants of a weight file through the loader, images whose
//! headers claim huge sizes, a 4K pair on a device that cannot hold it, a memory cap, two runs
//! writing into one output folder, allocations the device refuses and a lost device. Every
//! case is an error value (on the command line: one `error:` line and the exit code the help
//! promises), never a panic or a hang, and no case loses another run's work.

mod common;
use common::cli::*;
use common::{rng, uniform};

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use drnet_wgpu::model::{Network, WeightFile};
use drnet_wgpu::{io, Engine, Error, Gpu, RgbImage, Shape, Tensor};
use rand::Rng;

fn default_weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/drnet-default.safetensors")
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// A PNG whose header says `w x h` (colour type 0 grey / 2 RGB, `depth` bits) followed by a
/// few bytes of image data, far too few: a reader that trusts the header before checking it
/// would try to decode (and allocate) the whole image.
fn png_header_only(w: u32, h: u32, color: u8, depth: u8) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        out.extend((data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend(data);
        out.extend(&body);
        out.extend(crc32(&body).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([depth, color, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    // a zlib stream of a few zero bytes (a fraction of one row)
    chunk(b"IDAT", &[0x78, 0x9c, 0x63, 0x60, 0x00, 0x00, 0x00, 0x02, 0x00, 0x01]);
    chunk(b"IEND", &[]);
    out
}

/// No output folder was created, and the run did not get as far as the network.
fn nothing_done(o: &std::process::Output, out: &Path) {
    assert!(!out.exists(), "the failed run left '{}' behind", out.display());
    assert!(!text(&o.stdout).contains("inference"), "the network ran:\n{}", text(&o.stdout));
}

#[test]
fn weight_file_mutants_load_or_fail_cleanly() {
    const MUTANTS: usize = 300;
    let golden = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_norefine.weights.safetensors")).unwrap();
    let n = u64::from_le_bytes(golden[..8].try_into().unwrap()) as usize;
    let header = &golden[8..8 + n];
    let body = &golden[8 + n..];
    // where the header holds numbers (shapes, offsets, the config's values)
    let digit_runs: Vec<(usize, usize)> = {
        let mut v = Vec::new();
        let mut i = 0;
        while i < header.len() {
            if header[i].is_ascii_digit() {
                let s = i;
                while i < header.len() && header[i].is_ascii_digit() {
                    i += 1;
                }
                v.push((s, i));
            } else {
                i += 1;
            }
        }
        v
    };
    let with_header = |h: &[u8]| {
        let mut b = (h.len() as u64).to_le_bytes().to_vec();
        b.extend(h);
        b.extend(body);
        b
    };
    let mut r = rng(22);
    let (mut loaded, mut refused) = (0, 0);
    let mut first_words = std::collections::BTreeMap::new();
    for i in 0..MUTANTS {
        let (how, bytes): (&str, Vec<u8>) = match r.gen_range(0..8) {
            0 => {
                let mut h = header.to_vec();
                let p = r.gen_range(0..h.len());
                h[p] = r.gen();
                ("a random header byte", with_header(&h))
            }
            1 => {
                let mut h = header.to_vec();
                let p = r.gen_range(0..h.len());
                h[p] = b"{}[]\",:0123456789-.eE \\"[r.gen_range(0..24)];
                ("a JSON character in the header", with_header(&h))
            }
            2 => {
                let (s, e) = digit_runs[r.gen_range(0..digit_runs.len())];
                let extreme = ["0", "1", "4294967296", "2147483648", "18446744073709551615", "99999999999999999999999", "-1", "1e9", "7"];
                let mut h = header[..s].to_vec();
                h.extend(extreme[r.gen_range(0..extreme.len())].as_bytes());
                h.extend(&header[e..]);
                ("a number in the header (shape, offset or config)", with_header(&h))
            }
            3 => {
                let mut b = golden.clone();
                let v: u64 = match r.gen_range(0..3) {
                    0 => r.gen(),
                    1 => (n as u64).wrapping_add(r.gen_range(1..64)),
                    _ => (n as u64).saturating_sub(r.gen_range(1..64)),
                };
                b[..8].copy_from_slice(&v.to_le_bytes());
                ("the header length", b)
            }
            4 => ("truncated", golden[..r.gen_range(0..golden.len())].to_vec()),
            5 => {
                // an f16 NaN or infinity, or random bytes, in the tensor data
                let mut b = golden.clone();
                let p = 8 + n + 2 * r.gen_range(0..body.len() / 2);
                let v: [u8; 2] = match r.gen_range(0..3) {
                    0 => [0xff, 0x7f],
                    1 => [0x00, 0x7c],
                    _ => r.gen(),
                };
                b[p..p + 2].copy_from_slice(&v);
                ("tensor data", b)
            }
            6 => {
                let mut b = golden.clone();
                let extra = r.gen_range(1..4096);
                b.extend((0..extra).map(|_| r.gen::<u8>()));
                ("trailing bytes", b)
            }
            _ => {
                // a stretch of the header zeroed
                let mut h = header.to_vec();
                let p = r.gen_range(0..h.len());
                let len = r.gen_range(1..64).min(h.len() - p);
                h[p..p + len].fill(b' ');
                ("a blanked stretch of the header", with_header(&h))
            }
        };
        let outcome = std::panic::catch_unwind(|| WeightFile::from_bytes(&bytes).and_then(|f| Network::load(&f).map(|_| ())));
        match outcome {
            Err(_) => panic!("mutant {i} ({how}) panicked the loader"),
            Ok(Ok(())) => loaded += 1,
            Ok(Err(e)) => {
                let m = e.to_string();
                assert!(!m.trim().is_empty(), "mutant {i} ({how}): an empty error");
                assert!(!m.contains("weights: weights:"), "mutant {i} ({how}): a repeated prefix: {m}");
                *first_words.entry(m.split_whitespace().take(3).collect::<Vec<_>>().join(" ")).or_insert(0) += 1;
                refused += 1;
            }
        }
    }
    println!("{MUTANTS} mutants: {loaded} loaded, {refused} refused; errors by their first words: {first_words:?}");
    // both outcomes happen, so the mutants test the checks and not only the parser's front
    assert!(refused >= MUTANTS / 3 && loaded > 0, "{loaded} loaded, {refused} refused");
}

#[test]
fn headers_claiming_huge_images_are_refused_before_decoding() {
    let d = temp_dir("robust-huge");
    let huge = d.join("huge.png");
    std::fs::write(&huge, png_header_only(100_000, 100_000, 0, 8)).unwrap();
    let huge16 = d.join("huge16.png");
    std::fs::write(&huge16, png_header_only(100_000, 100_000, 0, 16)).unwrap();
    let limit = format!("{} px a side", io::MAX_IMAGE_SIDE);
    // every reader: a stereo image, a KITTI disparity, a grey mask, a depth frame, the header alone
    let errs = [
        io::load_rgb(&huge).map(|_| ()),
        io::read_kitti_disparity(&huge16).map(|_| ()),
        io::load_gray8(&huge).map(|_| ()),
        drnet_wgpu::fusion::rgbd::read_depth_png(&huge16, 5000.0, None).map(|_| ()),
        io::image_size(&huge).map(|_| ()),
    ];
    for e in errs {
        let m = e.expect_err("a 100000x100000 image was read").to_string();
        assert!(m.contains("100000x100000") && m.contains(&limit), "{m}");
    }
    // a PFM whose header says more than the file holds, and a file past the largest PFM
    let pfm = d.join("huge.pfm");
    std::fs::write(&pfm, b"Pf\n100000 100000\n-1\n\0\0\0\0").unwrap();
    assert!(io::read_pfm(&pfm).is_err());
    // the command line: infer on the pair, eval on a list naming it; exit 2 before the device
    let out = d.join("out");
    let o = run(&[&"infer", &huge, &huge, &"--weights", &tiny_weights(), &"--out", &out]);
    fails(&o, 2, &limit);
    nothing_done(&o, &out);
    std::fs::write(d.join("list.txt"), "huge.png huge.png huge16.png\n").unwrap();
    let o = run(&[&"eval", &d.join("list.txt"), &"--layout", &"list", &"--weights", &tiny_weights()]);
    fails(&o, 2, &limit);
    assert!(!text(&o.stdout).contains("adapter:"), "eval opened the device before checking the images");
}

#[test]
fn a_4k_pair_on_lavapipe_stops_before_any_work() {
    // the images' headers say 3840x2160; their data is a few bytes, never decoded
    let d = temp_dir("robust-4k");
    let (l, r) = (d.join("l.png"), d.join("r.png"));
    std::fs::write(&l, png_header_only(3840, 2160, 2, 8)).unwrap();
    std::fs::write(&r, png_header_only(3840, 2160, 2, 8)).unwrap();
    let out = d.join("out");
    let o = run(&[&"infer", &l, &r, &"--weights", &default_weights(), &"--out", &out]);
    let err = text(&o.stderr);
    if o.status.success() || !err.contains("needs") {
        // a device that holds a 4K run of the default weights: it would run, which is fine
        println!("this device takes a 4K pair: {err}");
        return;
    }
    if err.contains("over this device's limit of") {
        // a device whose 3D textures are too small for it (SwiftShader: 2048 a side), refused
        // from the memory plan, before any work, naming the texture and the limit
        fails(&o, 2, "needs a 3D texture of 3840 x 2176 x");
        assert!(err.contains("use a smaller input"), "the error does not say what to do: {err}");
        nothing_done(&o, &out);
        return;
    }
    fails(&o, 2, "a 3840x2160 pair (network at 3840x2176) needs");
    assert!(err.contains("--scale"), "the error does not say what to do: {err}");
    nothing_done(&o, &out);
    // bench the same size, and a size whose arithmetic would overflow
    let o = run(&[&"bench", &"--width", &"3840", &"--height", &"2160", &"--runs", &"1"]);
    fails(&o, 2, "needs");
    assert!(!text(&o.stdout).contains("timing:"), "bench started timing");
    fails(&run(&[&"bench", &"--width", &"4294967295"]), 2, "largest side");
    fails(&run(&[&"bench", &"--width", &"4096", &"--height", &"4096", &"--maxdisp", &"8", &"--unrefined"]), 2, "needs");
}

#[test]
fn a_memory_cap_refuses_before_allocating() {
    let gpu = Arc::new(Gpu::from_env().unwrap());
    let engine = Engine::from_file(gpu, &tiny_weights()).unwrap().with_max_memory(Some(1 << 20));
    let need = engine.memory_need(48, 64, engine.graph_options()).unwrap();
    assert!(need.bytes() > 1 << 20, "{need:?}");
    let img = RgbImage::filled(64, 48, [0.5, 0.4, 0.3]);
    match engine.infer(&img, &img, &Default::default()) {
        Err(e @ Error::OutOfMemory { .. }) => {
            let m = e.to_string();
            assert!(m.contains("a 64x48 pair") && m.contains("--max-memory") && m.contains("activations"), "{m}");
        }
        other => panic!("expected the cap's error, got {:?}", other.map(|o| o.width)),
    }
    // the command line: --max-memory, and a size that is not one
    let d = temp_dir("robust-cap");
    let (l, r) = write_pair(&d, "l.png", "r.png", 5);
    let out = d.join("out");
    let o = run(&[&"infer", &l, &r, &"--weights", &tiny_weights(), &"--out", &out, &"--max-memory", &"1M"]);
    fails(&o, 2, "the memory cap set (--max-memory)");
    nothing_done(&o, &out);
    let o = run(&[&"infer", &l, &r, &"--weights", &tiny_weights(), &"--out", &out, &"--max-memory", &"lots"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
}

#[test]
fn allocations_the_device_refuses_are_errors() {
    let gpu = Gpu::from_env().unwrap();
    // 1 TiB in one texture: within the dimension limits, over any device's memory
    let dim = gpu.limits.max_texture_dimension_3d.min(4096);
    let s = Shape::new(4 * dim, 1, dim, dim);
    match Tensor::new(&gpu, s, "huge") {
        Err(e @ Error::Device { .. }) => {
            let m = e.to_string();
            assert!(m.contains("'huge'") && m.contains("out of device memory"), "{m}");
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => println!("this device allocated {} (lazily): nothing to check", drnet_wgpu::error::mib(s.bytes())),
    }
    // the device still works after the refusal
    let t = Tensor::from_data(&gpu, Shape::map(4, 2, 2), &[1.0; 16], "after").unwrap();
    assert_eq!(t.read(&gpu).unwrap(), vec![1.0; 16]);
}

#[test]
fn a_lost_device_is_an_error_not_a_panic_or_a_hang() {
    let gpu = Arc::new(Gpu::from_env().unwrap());
    let engine = Engine::from_file(gpu.clone(), &tiny_weights()).unwrap();
    let mut r = rng(7);
    let l = RgbImage::new(40, 24, uniform(&mut r, 40 * 24 * 3).iter().map(|v| 0.5 + 0.5 * v).collect()).unwrap();
    engine.infer(&l, &l, &Default::default()).unwrap();
    gpu.device.destroy();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let first = engine.infer(&l, &l, &Default::default()).map(|_| ());
        let again = engine.infer(&l, &l, &Default::default()).map(|_| ());
        let _ = tx.send((first, again));
    });
    // a guard against a hang, not a timing: the run takes well under a second
    let (first, again) = rx.recv_timeout(std::time::Duration::from_secs(300)).expect("inference on a lost device hung");
    for (what, res) in [("first", first), ("again", again)] {
        match res {
            Err(Error::DeviceLost { reason, .. }) => assert!(reason.contains("Destroyed"), "{reason}"),
            Err(Error::Device { detail, .. }) => println!("{what}: the device refused the run: {detail}"),
            other => panic!("{what}: expected an error on a lost device, got {other:?}"),
        }
    }
    assert!(gpu.lost().is_some(), "the lost callback did not run");
    assert!(matches!(gpu.check(), Err(Error::DeviceLost { .. })));
}

#[test]
fn two_runs_into_one_folder_keep_each_others_work() {
    let d = temp_dir("robust-shared");
    let (l, r) = write_pair(&d, "a.png", "a_r.png", 8);
    let (l2, r2) = write_pair(&d, "b.png", "b_r.png", 9);
    let junk = d.join("junk.safetensors");
    std::fs::write(&junk, b"not a weight file").unwrap();
    let weights = tiny_weights();
    for round in 0..2 {
        let shared = d.join(format!("shared{round}"));
        let cmd = |left: &Path, right: &Path, w: &Path| {
            let mut c = Command::new(BIN);
            c.args(["infer".as_ref(), left.as_os_str(), right.as_os_str(), "--weights".as_ref(), w.as_os_str(), "--out".as_ref(), shared.as_os_str()]);
            c
        };
        // a run that fails (its weights are junk) while two good runs write into the same
        // fresh folder, one of them the same names as the failed one
        let mut bad = cmd(&l, &r, &junk).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50 * round));
        let good_a = cmd(&l, &r, &weights).output().unwrap();
        let good_b = cmd(&l2, &r2, &weights).output().unwrap();
        let bad = bad.wait().unwrap();
        assert_eq!(bad.code(), Some(2));
        ok(&good_a);
        ok(&good_b);
        for f in ["a_disp.png", "a_disp.pfm", "a_occ.png", "b_disp.png", "b_disp_color.png"] {
            assert!(shared.join(f).is_file(), "round {round}: {f} lost");
        }
        io::read_pfm_map(shared.join("a_disp.pfm")).unwrap();
    }
    // two good runs writing the same names at once: both succeed, every file whole
    let shared = d.join("same-names");
    let spawn = || {
        Command::new(BIN)
            .args(["infer".as_ref(), l.as_os_str(), r.as_os_str(), "--weights".as_ref(), weights.as_os_str(), "--out".as_ref(), shared.as_os_str()])
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let (mut x, mut y) = (spawn(), spawn());
    assert!(x.wait().unwrap().success() && y.wait().unwrap().success());
    let disp = io::read_pfm_map(shared.join("a_disp.pfm")).unwrap();
    assert_eq!((disp.width, disp.height), (W as usize, H as usize));
    for e in std::fs::read_dir(&shared).unwrap() {
        let n = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!n.starts_with(io::TEMP_PREFIX), "temporary file {n} left");
    }
}

#[test]
fn extreme_camera_and_empty_ground_truth_are_refused() {
    let d = temp_dir("robust-small");
    let (l, r) = write_pair(&d, "l.png", "r.png", 10);
    let out = d.join("out");
    for (f, b) in [("1e30", "1e30"), ("1e-30", "1e-30")] {
        let o = run(&[&"infer", &l, &r, &"--weights", &tiny_weights(), &"--out", &out, &"--focal", &f, &"--baseline", &b]);
        fails(&o, 2, "do not fit a float");
        nothing_done(&o, &out);
    }
    // representable but implausible cameras: the outputs are written, with a warning saying
    // the 16-bit depth PNG saturates (far) or reads tiny depths as 1 mm (near)
    for (f, b, warning) in [("1e9", "1", "beyond 65.535 m"), ("1e-9", "1", "under 0.5 mm")] {
        let o = run(&[&"infer", &l, &r, &"--weights", &tiny_weights(), &"--out", &out, &"--focal", &f, &"--baseline", &b, &"--outputs", &"depth"]);
        ok(&o);
        let err = text(&o.stderr);
        assert!(err.contains("warning: ") && err.contains(warning), "expected a warning '{warning}' in:\n{err}");
        assert!(out.join("l_depth.png").is_file() && out.join("l_depth.pfm").is_file(), "depth maps written");
        std::fs::remove_dir_all(&out).unwrap();
    }
    // a weight file whose config asks for a pad multiple of 2^31
    let bytes = std::fs::read(tiny_weights()).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = String::from_utf8(bytes[8..8 + n].to_vec()).unwrap().replace("\\\"pad_multiple\\\": 32", "\\\"pad_multiple\\\": 2147483648");
    assert!(header.contains("2147483648"));
    let mut file = (header.len() as u64).to_le_bytes().to_vec();
    file.extend(header.as_bytes());
    file.extend(&bytes[8 + n..]);
    let pad = d.join("pad.safetensors");
    std::fs::write(&pad, file).unwrap();
    fails(&run(&[&"infer", &l, &r, &"--weights", &pad, &"--out", &out]), 2, "pad_multiple must be a multiple of 8 from 8 to 1024");
    // eval where no ground-truth pixel is valid: an error, not an empty summary with exit 0
    let zero: Vec<u16> = vec![0; (W * H) as usize];
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(W, H, zero).unwrap().save(d.join("gt.png")).unwrap();
    std::fs::write(d.join("list.txt"), "l.png r.png gt.png\n").unwrap();
    fails(&run(&[&"eval", &d.join("list.txt"), &"--layout", &"list", &"--weights", &tiny_weights()]), 2, "no valid ground-truth pixel");
}
