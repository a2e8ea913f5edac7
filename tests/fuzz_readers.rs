//! Every reader of user files fuzzed with seeded, generated inputs: TUM frame lists
//! (`rgb.txt`, `depth.txt`) and trajectories, `camera.txt`, Middlebury `calib.txt`, PLY, PFM,
//! PNG / JPEG (header, decode, and the RGB, depth, KITTI-disparity and mask conversions), weight
//! files (safetensors, through the network's loading) and volume files. Each input must give a
//! value or an error, never a panic, within a second, and no reader may ask for more than
//! 1.5 GiB in one allocation.
//!
//! A mutation fuzzer with a coarse coverage signal, on the stable toolchain: each target starts
//! from valid files its writer makes and the kept corpus (`tests/fuzz/TARGET/`), and mutates a
//! corpus input 1 to 8 times (bit flips, interesting bytes, the format's tokens, deletions,
//! duplications, insertions, truncation, splices with another input, numbers replaced by edge
//! values, a chunk repeated); an input whose outcome is new (its error message with the
//! numbers and quoted text taken out: which check of the reader refused it, or a value) joins
//! the corpus, so the checks behind the first are reached. The RNG is seeded
//! (`DRNET_FUZZ_SEED`, default 38): a run is reproducible input by input.
//!
//! CI runs it for `DRNET_FUZZ_SECONDS` (default 60) split over the targets;
//! `DRNET_FUZZ_SECONDS=1200 cargo test --release --test fuzz_readers -- --nocapture` is the long
//! run (docs/fusion.md has its figures), and `DRNET_FUZZ_SAVE=DIR` writes each target's new
//! outcomes there (the kept corpus is a small selection of them).

use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use drnet_wgpu::fusion::camera::{format_camera_file, parse_camera_file, CameraFile};
use drnet_wgpu::fusion::rgbd::{depth_png_of, format_frame_list, parse_frame_list};
use drnet_wgpu::fusion::trajectory::{format_tum, parse_tum, StampedPose};
use drnet_wgpu::fusion::tsdf::{HostVolume, TsdfParams, Voxel};
use drnet_wgpu::fusion::volume::{BlockData, VolumeExtra, VolumeFile};
use drnet_wgpu::fusion::{Intrinsics, Pose};
use drnet_wgpu::io::calib::parse_middlebury_calib;
use drnet_wgpu::io::disparity::kitti_disparity_of;
use drnet_wgpu::io::image::{decode_image, gray8_of, image_size_of, rgb_of};
use drnet_wgpu::io::{encode_pfm, parse_pfm, parse_ply, Mesh, PfmImage, PlyFormat};
use drnet_wgpu::model::{Network, WeightFile};
use rand::{rngs::SmallRng, Rng, SeedableRng};

// ---------------------------------------------------------------- allocation accounting

/// Counts the largest single allocation asked for while an input runs.
struct Counting;

static LARGEST: AtomicUsize = AtomicUsize::new(0);
const MAX_ALLOCATION: usize = 3 << 29; // 1.5 GiB

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LARGEST.fetch_max(l.size(), Ordering::Relaxed);
        System.alloc(l)
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        LARGEST.fetch_max(l.size(), Ordering::Relaxed);
        System.alloc_zeroed(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        LARGEST.fetch_max(n, Ordering::Relaxed);
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

// ---------------------------------------------------------------- the targets

type Outcome = Result<String, String>;

struct Target {
    name: &'static str,
    /// Largest input generated.
    max_len: usize,
    seeds: fn() -> Vec<Vec<u8>>,
    run: fn(&[u8]) -> Outcome,
    /// The format's tokens, for insertions.
    dict: &'static [&'static [u8]],
    /// Makes a mutated input's checksums right again (half the inputs), so the checks behind
    /// them are reached.
    fixup: Option<fn(&mut Vec<u8>)>,
}

/// A PNG's chunk CRCs recomputed (each chunk's type and data).
fn fix_png_crcs(x: &mut Vec<u8>) {
    let mut at = 8;
    while at + 12 <= x.len() {
        let len = u32::from_be_bytes(x[at..at + 4].try_into().unwrap()) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|&e| e + 4 <= x.len()) else { return };
        let crc = crc32fast::hash(&x[at + 4..end]);
        x[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
}

/// A volume file's checksum recomputed as `src/fusion/volume/persist.rs` documents it (so this
/// also checks the documentation against the reader), when its layout still parses.
fn fix_volume_checksum(x: &mut Vec<u8>) {
    let Ok((n, meta)) = safetensors::SafeTensors::read_metadata(x) else { return };
    let Ok(st) = safetensors::SafeTensors::deserialize(x) else { return };
    let meta: std::collections::BTreeMap<String, String> = meta.metadata().clone().unwrap_or_default().into_iter().collect();
    let mut h = crc32fast::Hasher::new();
    for (k, v) in meta.iter().filter(|(k, _)| k.as_str() != "checksum") {
        h.update(k.as_bytes());
        h.update(&[0]);
        h.update(v.as_bytes());
        h.update(&[0]);
    }
    let mut tensors = st.tensors();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    for (name, t) in &tensors {
        h.update(name.as_bytes());
        h.update(&[0]);
        h.update(format!("{:?}", t.dtype()).as_bytes());
        h.update(&[0]);
        for &d in t.shape() {
            h.update(&(d as u64).to_le_bytes());
        }
        h.update(&[0xff]);
        h.update(t.data());
    }
    let sum = format!("crc32:{:08x}", h.finalize());
    let header = &x[8..8 + n.min(x.len() - 8)];
    if let Some(i) = header.windows(20).position(|w| w.starts_with(b"\"checksum\":\"crc32:")) {
        let at = 8 + i + 12;
        if at + 14 <= x.len() {
            x[at..at + 14].copy_from_slice(sum.as_bytes());
        }
    }
}

fn path() -> &'static Path {
    Path::new("fuzz-input")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

fn frame_list_seeds() -> Vec<Vec<u8>> {
    let e: Vec<(f64, String)> = (0..4).map(|i| (1305031102.175304 + 0.033 * i as f64, format!("rgb/{i}.png"))).collect();
    vec![format_frame_list("colour images", &e).into_bytes(), b"# comment\n1.0 depth/1.png\n\n2.5 depth/2.png # trailing\n".to_vec()]
}

fn poses() -> Vec<StampedPose> {
    let q = |a: f64| [0.1 * a.sin(), 0.2, -0.3 * a.cos(), 0.9];
    (0..3).map(|i| StampedPose { timestamp: 100.0 + i as f64 / 30.0, pose: Pose::from_quaternion([0.1 * i as f64, -0.5, 1.25], q(i as f64)).unwrap() }).collect()
}

fn tum_seeds() -> Vec<Vec<u8>> {
    vec![format_tum(&poses()).into_bytes(), b"1305031102.1758 1.3405 0.6266 1.6575 0.6574 0.6126 -0.2949 -0.3248\n".to_vec()]
}

fn camera_seeds() -> Vec<Vec<u8>> {
    let k = Intrinsics { fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480 };
    vec![
        format_camera_file(&CameraFile { intrinsics: k, depth_scale: 5000.0, baseline: Some(0.12) }).into_bytes(),
        b"fx=500\nfy: 500\ncx 100 # c\ncy 80\nwidth 200\nheight 160\n".to_vec(),
    ]
}

fn calib_seeds() -> Vec<Vec<u8>> {
    vec![
        b"cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\ncam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\ndoffs=131.111\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=280\nisint=0\nvmin=31\nvmax=257\ndyavg=0.918\ndymax=1.516\n".to_vec(),
        b"cam0=[541.764 0 553.869; 0 541.764 232.396; 0 0 1]\nbaseline=59.7\nwidth=942\nheight=489\nndisp=64\n".to_vec(),
    ]
}

fn ply_seeds() -> Vec<Vec<u8>> {
    let mesh = Mesh {
        positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5], [1.0, 1.0, 0.25]],
        normals: vec![[0.0, 0.0, 1.0]; 4],
        colors: vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]],
        triangles: vec![[0, 1, 2], [1, 3, 2]],
    };
    let dir = std::env::temp_dir().join(format!("drnet-fuzz-ply-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut out = Vec::new();
    for (i, f) in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian].into_iter().enumerate() {
        let p = dir.join(format!("{i}.ply"));
        drnet_wgpu::io::write_mesh_ply(&p, &mesh, f).unwrap();
        out.push(std::fs::read(&p).unwrap());
    }
    let _ = std::fs::remove_dir_all(&dir);
    out.push(b"ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty double x\nproperty double y\nproperty double z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n\x3f\xf0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\x40\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0".to_vec());
    out
}

fn pfm_seeds() -> Vec<Vec<u8>> {
    let one = PfmImage { width: 3, height: 2, channels: 1, data: vec![1.0, 2.5, f32::INFINITY, -4.0, 0.0, 7.0] };
    let three = PfmImage { width: 2, height: 1, channels: 3, data: vec![0.1, 0.2, 0.3, 0.4, 0.5, 0.6] };
    let mut big = b"Pf\n2 1\n1.0\n".to_vec();
    big.extend(1.5f32.to_be_bytes());
    big.extend(2.5f32.to_be_bytes());
    vec![encode_pfm(&one), encode_pfm(&three), big]
}

fn png_seeds() -> Vec<Vec<u8>> {
    let enc = |img: image::DynamicImage, f: image::ImageFormat| {
        let mut c = std::io::Cursor::new(Vec::new());
        img.write_to(&mut c, f).unwrap();
        c.into_inner()
    };
    let png = image::ImageFormat::Png;
    vec![
        enc(image::DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(5, 3, |x, y| image::Luma([(x * 1000 + y * 7) as u16]))), png),
        enc(image::DynamicImage::ImageRgb8(image::ImageBuffer::from_fn(4, 4, |x, y| image::Rgb([x as u8 * 60, y as u8 * 60, 7]))), png),
        enc(image::DynamicImage::ImageLuma8(image::ImageBuffer::from_fn(3, 2, |x, y| image::Luma([(x + y) as u8]))), png),
        enc(image::DynamicImage::ImageRgba16(image::ImageBuffer::from_fn(2, 2, |x, _| image::Rgba([x as u16, 2, 3, 65535]))), png),
        enc(image::DynamicImage::ImageRgb8(image::ImageBuffer::from_fn(8, 8, |x, y| image::Rgb([x as u8 * 30, y as u8 * 30, 99]))), image::ImageFormat::Jpeg),
    ]
}

fn weights_seeds() -> Vec<Vec<u8>> {
    let full = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_refine.weights.safetensors")).unwrap();
    // the same header with its tensors cut to the first: the checks of the loading, fast
    let n = u64::from_le_bytes(full[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&full[8..8 + n]).unwrap();
    let mut small = serde_json::Map::new();
    let mut end = 0;
    for (k, v) in header.as_object().unwrap() {
        if k == "__metadata__" {
            small.insert(k.clone(), v.clone());
        } else if v["data_offsets"][0] == 0 {
            end = v["data_offsets"][1].as_u64().unwrap() as usize;
            small.insert(k.clone(), v.clone());
        }
    }
    let mut h = serde_json::to_vec(&small).unwrap();
    h.resize(h.len().next_multiple_of(8), b' ');
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(&full[8 + n..8 + n + end]);
    vec![out, full]
}

fn volume_seeds() -> Vec<Vec<u8>> {
    let mut host = HostVolume::new(TsdfParams { voxel_size: 0.05, truncation: 0.2, block_budget: 8, ..Default::default() }).unwrap();
    host.allocate_blocks([[0, 0, 0], [1, -1, 2]]);
    host.fill_with(|p| Voxel { tsdf: (p[2] - 0.1).clamp(-0.2, 0.2) / 0.2, weight: 3.0, color: [0.5, 0.25, 1.0] });
    let mut extra = VolumeExtra::default();
    extra.text.insert("run".into(), "fuzz".into());
    extra.tables.insert("frames".into(), (3, vec![1.0, 2.0, 3.0]));
    let dir = std::env::temp_dir().join(format!("drnet-fuzz-vol-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut out = Vec::new();
    for (i, (blocks, extra)) in [(BlockData::from_host(&host), extra), (BlockData::default(), VolumeExtra::default())].into_iter().enumerate() {
        let p = dir.join(format!("{i}.safetensors"));
        VolumeFile { params: *host.params(), blocks, trajectory: poses(), extra }.write(&p).unwrap();
        out.push(std::fs::read(&p).unwrap());
    }
    let _ = std::fs::remove_dir_all(&dir);
    out
}

fn run_png(b: &[u8]) -> Outcome {
    let p = path();
    let (w, h) = image_size_of(b, p).map_err(err)?;
    let img = decode_image(b, p).map_err(err)?;
    let rgb = rgb_of(&img);
    assert_eq!(rgb.data.len(), rgb.width * rgb.height * 3);
    let depth = depth_png_of(img.clone(), p, 5000.0, Some((w, h))).map(|d| d.data.len());
    let kitti = kitti_disparity_of(img.clone(), p).map(|d| d.data.len());
    let mask = gray8_of(img, p).map(|m| m.2.len());
    Ok(format!("{} {} {}", depth.is_ok(), kitti.is_ok(), mask.is_ok()))
}

fn run_weights(b: &[u8]) -> Outcome {
    let f = WeightFile::from_bytes(b).map_err(err)?;
    Network::load(&f).map_err(err)?;
    Ok("loaded".into())
}

const NUMBERS: &[&str] = &["0", "-0", "1", "-1", "nan", "NaN", "inf", "-inf", "1e309", "-1e309", "1e-320", "4294967295", "4294967296", "18446744073709551615", "18446744073709551616", "9999999999999999999999", "0.5", "-2.5e3", "65536", "16385", "1e", ".", "+", "0x10"];

fn targets() -> Vec<Target> {
    vec![
        Target { name: "tum_list", fixup: None, max_len: 1 << 14, seeds: frame_list_seeds, run: |b| parse_frame_list(&text(b), path()).map(|v| format!("{}", v.len().min(3))).map_err(err), dict: &[b"#", b" ", b"\n", b"\t", b"rgb/x.png", b"1305031102.175304"] },
        Target { name: "tum_trajectory", fixup: None, max_len: 1 << 14, seeds: tum_seeds, run: |b| parse_tum(&text(b), path()).map(|v| format!("{}", v.len().min(3))).map_err(err), dict: &[b"#", b" ", b"\n", b"0 0 0 0 0 0 0", b"1 0 0 0"] },
        Target { name: "camera_txt", fixup: None, max_len: 1 << 12, seeds: camera_seeds, run: |b| parse_camera_file(&text(b), path()).map(|c| format!("{}", c.baseline.is_some())).map_err(err), dict: &[b"fx", b"fy", b"cx", b"cy", b"width", b"height", b"depth_scale", b"baseline", b"=", b":", b"#", b" ", b"\n"] },
        Target {
            name: "calib_txt",
            fixup: None,
           
            max_len: 1 << 12,
            seeds: calib_seeds,
            run: |b| parse_middlebury_calib(&text(b)).and_then(|c| drnet_wgpu::fusion::camera::calib_intrinsics(&c).map(|k| format!("{}", k.width)).map_err(err)),
            dict: &[b"cam0=", b"cam1=", b"[", b"]", b";", b"doffs=", b"baseline=", b"width=", b"height=", b"ndisp=", b"=", b"\n"],
        },
        Target {
            name: "ply",
            fixup: None,
           
            max_len: 1 << 14,
            seeds: ply_seeds,
            run: |b| parse_ply(b).map(|m| format!("{} {} {}", m.vertex_count().min(2), m.triangle_count().min(2), m.colors.len().min(1))),
            dict: &[b"ply\n", b"format ascii 1.0\n", b"format binary_little_endian 1.0\n", b"element vertex 4294967296\n", b"element face 99999999999999\n", b"element thing 1000000000000\n", b"property float x\n", b"property list uchar int vertex_indices\n", b"property list uint float junk\n", b"property double nx\n", b"property uchar red\n", b"end_header\n", b"comment ", b" 4000000000 ", b" -1 "],
        },
        Target { name: "pfm", fixup: None, max_len: 1 << 13, seeds: pfm_seeds, run: |b| parse_pfm(b).map(|p| format!("{}", p.channels)), dict: &[b"Pf", b"PF", b"\n", b" ", b"-1.0", b"1.0", b"16384", b"4294967296", b"18446744073709551615"] },
        Target { name: "png", max_len: 1 << 13, seeds: png_seeds, run: run_png, fixup: Some(fix_png_crcs), dict: &[b"IHDR", b"IDAT", b"IEND", b"PLTE", b"tRNS", b"\x89PNG\r\n\x1a\n", b"\x7f\xff\xff\xff", b"\0\0@\0", b"\xff\xd8\xff", b"\xff\xc0"] },
        Target { name: "weights", fixup: None, max_len: 1 << 23, seeds: weights_seeds, run: run_weights, dict: &[b"\"dtype\":\"F16\"", b"\"shape\":[]", b"\"maxdisp\":", b"\"refinement\":false", b"99999999999", b"-1", b"\"F64\"", b"__metadata__", b"format_version"] },
        Target { name: "volume", max_len: 1 << 15, seeds: volume_seeds, run: |b| VolumeFile::parse(b, path()).map(|f| format!("{} {}", f.blocks.len().min(2), f.trajectory.len().min(2))).map_err(err), fixup: Some(fix_volume_checksum), dict: &[b"\"version\":\"2\"", b"\"shape\":[0,13]", b"\"dtype\":\"U8\"", b"extra.", b"checksum", b"crc32:00000000", b"block_budget", b"\"data_offsets\":[0,0]"] },
    ]
}

// ---------------------------------------------------------------- the fuzzer

/// An outcome with the numbers and the quoted text taken out, its first words: which check of
/// the reader answered (or the value's shape).
fn class(o: &Outcome) -> String {
    let s = match o {
        Ok(v) => return format!("ok {v}"),
        Err(e) => e.replace("fuzz-input", ""),
    };
    // a quoted span ends at a quote followed by a space, a colon, a comma, a bracket or the end
    let b = s.as_bytes();
    let mut out = String::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'\'' || c == b'"' {
            let end = (i + 1..b.len()).find(|&j| b[j] == c && b.get(j + 1).is_none_or(|n| b" :,)]".contains(n)));
            if let Some(j) = end {
                out.push('?');
                i = j + 1;
                continue;
            }
        }
        if c.is_ascii_lowercase() || c == b' ' {
            if !(c == b' ' && out.ends_with(' ')) {
                out.push(c as char);
            }
        }
        i += 1;
    }
    out.split_whitespace().take(6).map(|w| &w[..w.len().min(8)]).collect::<Vec<_>>().join(" ")
}

fn mutate(x: &mut Vec<u8>, rng: &mut SmallRng, t: &Target, corpus: &[Vec<u8>]) {
    const BYTES: &[u8] = &[0, 1, 0x7f, 0x80, 0xff, b'\n', b' ', b'#', b'-', b'.', b'e', b'0', b'9', b'=', b'[', b']', b'"', b'{', b'}', b','];
    let pos = |rng: &mut SmallRng, x: &Vec<u8>| if x.is_empty() { 0 } else { rng.gen_range(0..=x.len()) };
    match rng.gen_range(0..11) {
        0 | 1 if !x.is_empty() => {
            let i = rng.gen_range(0..x.len());
            x[i] ^= 1 << rng.gen_range(0..8);
        }
        2 if !x.is_empty() => {
            let i = rng.gen_range(0..x.len());
            x[i] = BYTES[rng.gen_range(0..BYTES.len())];
        }
        3 if !x.is_empty() => {
            let i = rng.gen_range(0..x.len());
            let n = rng.gen_range(1..=16.min(x.len() - i));
            x.drain(i..i + n);
        }
        4 => {
            let i = pos(rng, x);
            let tok = if rng.gen_bool(0.5) { t.dict[rng.gen_range(0..t.dict.len())] } else { NUMBERS[rng.gen_range(0..NUMBERS.len())].as_bytes() };
            x.splice(i..i, tok.iter().copied());
        }
        5 if !x.is_empty() => {
            let (a, b) = (rng.gen_range(0..x.len()), rng.gen_range(0..x.len()));
            let (a, b) = (a.min(b), a.max(b).min(a + 64));
            let chunk: Vec<u8> = x[a..=b.min(x.len() - 1)].to_vec();
            let i = pos(rng, x);
            x.splice(i..i, chunk);
        }
        6 if !x.is_empty() => x.truncate(rng.gen_range(0..x.len())),
        7 => {
            let other = &corpus[rng.gen_range(0..corpus.len())];
            if !other.is_empty() {
                let a = rng.gen_range(0..other.len());
                let b = (a + rng.gen_range(1..256)).min(other.len());
                let i = pos(rng, x);
                x.splice(i..i, other[a..b].iter().copied());
            }
        }
        8 => {
            // a number replaced by an edge value (binary formats have text headers)
            let starts: Vec<usize> = (0..x.len()).filter(|&i| x[i].is_ascii_digit() && (i == 0 || !x[i - 1].is_ascii_digit())).collect();
            if let Some(&i) = starts.get(rng.gen_range(0..starts.len().max(1))) {
                let mut j = i;
                while j < x.len() && (x[j].is_ascii_digit() || x[j] == b'.' || x[j] == b'e') {
                    j += 1;
                }
                x.splice(i..j, NUMBERS[rng.gen_range(0..NUMBERS.len())].bytes());
            }
        }
        9 if !x.is_empty() => {
            // a chunk repeated: long lines, many elements
            let a = rng.gen_range(0..x.len());
            let b = (a + rng.gen_range(1..32)).min(x.len());
            let chunk: Vec<u8> = x[a..b].to_vec();
            for _ in 0..rng.gen_range(2..200) {
                x.splice(b..b, chunk.iter().copied());
            }
        }
        _ => {
            let i = pos(rng, x);
            let n = rng.gen_range(1..8);
            x.splice(i..i, (0..n).map(|_| rng.gen::<u8>()));
        }
    }
    if x.len() > t.max_len {
        x.truncate(t.max_len);
    }
}

/// The input running now and since when (ms since the fuzzer's start), for the watchdog.
static CURRENT: Mutex<(String, Vec<u8>)> = Mutex::new((String::new(), Vec::new()));
static STARTED_MS: AtomicU64 = AtomicU64::new(0);
const HANG: Duration = Duration::from_secs(1);

#[derive(Default)]
struct Stats {
    inputs: u64,
    panics: Vec<(String, Vec<u8>)>,
    slow: Vec<(Duration, Vec<u8>)>,
    classes: usize,
    slowest: Duration,
    largest_alloc: usize,
}

fn fuzz(t: &Target, budget: Duration, max_inputs: u64, seed: u64, save: Option<&Path>, epoch: Instant) -> Stats {
    let mut rng = SmallRng::seed_from_u64(seed ^ t.name.bytes().fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(b as u64)));
    let mut corpus = (t.seeds)();
    let kept = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz").join(t.name);
    if let Ok(rd) = std::fs::read_dir(&kept) {
        let mut files: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
        files.sort();
        corpus.extend(files.iter().filter_map(|f| std::fs::read(f).ok()));
    }
    let mut seen = HashSet::new();
    let mut st = Stats::default();
    let start = Instant::now();
    let mut i = 0usize;
    while st.inputs < max_inputs && start.elapsed() < budget {
        // the corpus as it is first, then mutations
        let input = if i < corpus.len() {
            corpus[i].clone()
        } else {
            let mut x = corpus[rng.gen_range(0..corpus.len())].clone();
            for _ in 0..(1 << rng.gen_range(0..4)) {
                mutate(&mut x, &mut rng, t, &corpus);
            }
            if let (Some(f), true) = (t.fixup, rng.gen_bool(0.5)) {
                f(&mut x);
            }
            x
        };
        i += 1;
        {
            let mut c = CURRENT.lock().unwrap();
            c.0 = t.name.to_string();
            c.1.clone_from(&input);
        }
        LARGEST.store(0, Ordering::Relaxed);
        STARTED_MS.store(epoch.elapsed().as_millis() as u64 + 1, Ordering::SeqCst);
        let t0 = Instant::now();
        let out = std::panic::catch_unwind(|| (t.run)(&input));
        let took = t0.elapsed();
        STARTED_MS.store(0, Ordering::SeqCst);
        st.inputs += 1;
        st.slowest = st.slowest.max(took);
        st.largest_alloc = st.largest_alloc.max(LARGEST.load(Ordering::Relaxed));
        if took > HANG {
            st.slow.push((took, input.clone()));
        }
        match out {
            Err(p) => {
                let msg = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default();
                if st.panics.len() < 20 {
                    st.panics.push((msg, input));
                }
            }
            Ok(o) => {
                if seen.insert(class(&o)) {
                    if let Some(dir) = save {
                        let d = dir.join(t.name);
                        std::fs::create_dir_all(&d).unwrap();
                        std::fs::write(d.join(format!("{:05}", seen.len())), &input).unwrap();
                    }
                    if corpus.len() < 4000 {
                        corpus.push(input);
                    }
                }
            }
        }
    }
    st.classes = seen.len();
    if std::env::var("DRNET_FUZZ_CLASSES").is_ok_and(|v| v == t.name) {
        for c in seen.iter().take(30) {
            println!("  {c}");
        }
    }
    st
}

#[test]
fn every_reader_of_user_files_survives_generated_inputs() {
    std::panic::set_hook(Box::new(|_| {})); // the panics are counted, not printed
    let seconds: f64 = std::env::var("DRNET_FUZZ_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(60.0);
    let max_inputs: u64 = std::env::var("DRNET_FUZZ_INPUTS").ok().and_then(|v| v.parse().ok()).unwrap_or(u64::MAX);
    let seed: u64 = std::env::var("DRNET_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(38);
    let save = std::env::var_os("DRNET_FUZZ_SAVE").map(PathBuf::from);
    let epoch = Instant::now();
    // the watchdog: an input running for over a minute is a hang; save it and stop
    std::thread::spawn(move || loop {
        std::thread::sleep(Duration::from_millis(250));
        let s = STARTED_MS.load(Ordering::SeqCst);
        if s > 0 && epoch.elapsed().as_millis() as u64 > s + 60_000 {
            let c = CURRENT.lock().unwrap();
            let f = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-hang-{}", c.0));
            let _ = std::fs::write(&f, &c.1);
            eprintln!("a {} input has run for over a minute: a hang, saved to {}", c.0, f.display());
            std::process::abort();
        }
    });
    let targets = targets();
    let budget = Duration::from_secs_f64(seconds / targets.len() as f64);
    let mut failures = Vec::new();
    let mut total = 0;
    for t in &targets {
        let st = fuzz(t, budget, max_inputs, seed, save.as_deref(), epoch);
        total += st.inputs;
        println!(
            "{:<15} {:>9} inputs, {:>4} outcomes, {} panics, {} over {HANG:?}; slowest {:.1} ms, largest allocation {:.1} MiB",
            t.name,
            st.inputs,
            st.classes,
            st.panics.len(),
            st.slow.len(),
            st.slowest.as_secs_f64() * 1e3,
            st.largest_alloc as f64 / 1048576.0
        );
        for (msg, input) in &st.panics {
            let f = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-panic-{}-{}", t.name, failures.len()));
            std::fs::write(&f, input).unwrap();
            failures.push(format!("{}: panic '{msg}' (input saved to {})", t.name, f.display()));
        }
        for (took, input) in st.slow.iter().take(3) {
            let f = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-slow-{}-{}", t.name, failures.len()));
            std::fs::write(&f, input).unwrap();
            failures.push(format!("{}: an input took {took:?} (saved to {})", t.name, f.display()));
        }
        if st.largest_alloc > MAX_ALLOCATION {
            failures.push(format!("{}: an input asked for {} bytes in one allocation", t.name, st.largest_alloc));
        }
    }
    println!("{total} inputs in {:.1} s", epoch.elapsed().as_secs_f64());
    let _ = std::panic::take_hook();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
