//! Running the `drnet-wgpu` binary in tests: the command, its exit code and one-line errors,
//! seeded stereo pairs, the tiny weight file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub const BIN: &str = env!("CARGO_BIN_EXE_drnet-wgpu");
pub const W: u32 = 64;
pub const H: u32 = 48;

pub fn tiny_weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_refine.weights.safetensors")
}

/// A fresh, empty folder for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A seeded, textured stereo pair: smooth colour blobs plus noise; the right view is the left
/// one shifted by 3 px (a fronto-parallel scene at disparity 3).
pub fn write_pair(dir: &Path, left: &str, right: &str, seed: u64) -> (PathBuf, PathBuf) {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    let wide = W + 8;
    let mut px = vec![[0u8; 3]; (wide * H) as usize];
    let (fx, fy, ph) = (0.2 + 0.3 * next(), 0.2 + 0.3 * next(), 6.0 * next());
    for y in 0..H {
        for x in 0..wide {
            let mut c = [0u8; 3];
            for (k, v) in c.iter_mut().enumerate() {
                let t = (x as f32 * fx + k as f32 + ph).sin() * (y as f32 * fy - k as f32).cos();
                *v = (127.0 + 90.0 * t + 38.0 * (next() - 0.5)).clamp(0.0, 255.0) as u8;
            }
            px[(y * wide + x) as usize] = c;
        }
    }
    let crop = |x0: u32| {
        let mut img = image::RgbImage::new(W, H);
        for y in 0..H {
            for x in 0..W {
                img.put_pixel(x, y, image::Rgb(px[(y * wide + x + x0) as usize]));
            }
        }
        img
    };
    let (l, r) = (dir.join(left), dir.join(right));
    if let Some(p) = l.parent() {
        std::fs::create_dir_all(p).unwrap();
    }
    if let Some(p) = r.parent() {
        std::fs::create_dir_all(p).unwrap();
    }
    crop(3).save(&l).unwrap();
    crop(0).save(&r).unwrap();
    (l, r)
}

pub fn run(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let mut c = Command::new(BIN);
    for a in args {
        c.arg(a);
    }
    c.output().expect("run drnet-wgpu")
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Asserts success and returns stdout.
pub fn ok(o: &Output) -> String {
    assert!(o.status.success(), "exit {:?}\nstdout:\n{}\nstderr:\n{}", o.status.code(), text(&o.stdout), text(&o.stderr));
    text(&o.stdout)
}

/// Asserts a failure with `code`, a single `error:` line naming `needle`, and no panic.
pub fn fails(o: &Output, code: i32, needle: &str) {
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "stderr:\n{err}\nstdout:\n{}", text(&o.stdout));
    assert!(!err.contains("panicked"), "panic:\n{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got:\n{err}");
    assert!(lines[0].starts_with("error: "), "{err}");
    assert!(lines[0].contains(needle), "expected '{needle}' in: {err}");
}

