//! Fusion inputs and outputs: PLY meshes, camera files, TUM trajectories (and the ATE), TUM
//! RGB-D folders with their errors.

use drnet_wgpu::fusion::camera::{self, CameraFile};
use drnet_wgpu::fusion::rgbd::{self, RgbdOptions, RgbdSequence};
use drnet_synthetic::{default_intrinsics, table_orbit, table_scene, write_sequence};
use drnet_wgpu::fusion::trajectory::{self, StampedPose};
use drnet_wgpu::fusion::{Intrinsics, Mesh, Pose};
use drnet_wgpu::io::{self, FloatMap, PlyFormat};
use drnet_wgpu::Error;
use std::path::Path;

mod common;
use common::TempDir;

/// A small seeded mesh: a square pyramid (5 vertices, 6 triangles) with normals and colours.
fn pyramid() -> Mesh {
    Mesh {
        positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 0.75]],
        normals: vec![[0.0, 0.0, -1.0], [0.6, 0.0, 0.8], [0.0, 0.6, 0.8], [-0.6, 0.0, 0.8], [0.0, 0.0, 1.0]],
        colors: vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30], [200, 100, 50]],
        triangles: vec![[0, 2, 1], [0, 3, 2], [0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]],
    }
}

fn message(e: &Error) -> String {
    e.to_string()
}

fn expect_dataset_err(r: Result<impl std::fmt::Debug, Error>, path_end: &str, needle: &str) {
    match r {
        Err(Error::Dataset { path, message }) => {
            assert!(path.to_string_lossy().ends_with(path_end), "path {} should end with {path_end} ({message})", path.display());
            assert!(message.contains(needle), "message '{message}' should contain '{needle}'");
        }
        other => panic!("expected a dataset error about {path_end} ('{needle}'), got {other:?}"),
    }
}

// ---------------------------------------------------------------------------------- PLY

#[test]
fn ply_mesh_round_trip_binary_and_ascii() {
    let d = TempDir::new("plym");
    let m = pyramid();
    for (fmt, name) in [(PlyFormat::BinaryLittleEndian, "b.ply"), (PlyFormat::Ascii, "a.ply")] {
        let p = d.join(name);
        io::write_mesh_ply(&p, &m, fmt).unwrap();
        let back = io::read_ply(&p).unwrap();
        assert_eq!(back, m, "{name}");
    }
    // the binary layout: header then 5 * (12 + 12 + 3) vertex bytes, 6 * 13 face bytes
    let bytes = std::fs::read(d.join("b.ply")).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
    for line in ["element vertex 5", "property float nx", "property uchar red", "element face 6", "property list uchar int vertex_indices"] {
        assert!(header.contains(line), "{line} in {header}");
    }
    assert_eq!(bytes.len() - end, 5 * 27 + 6 * 13);
    // a mesh without normals and colours writes only positions
    let bare = Mesh { normals: vec![], colors: vec![], ..pyramid() };
    io::write_mesh_ply(d.join("bare.ply"), &bare, PlyFormat::BinaryLittleEndian).unwrap();
    assert_eq!(io::read_ply(d.join("bare.ply")).unwrap(), bare);
}

#[test]
fn ply_writer_refuses_bad_meshes_and_writes_nothing() {
    let d = TempDir::new("plyw");
    let mut bad_index = pyramid();
    bad_index.triangles.push([0, 1, 5]);
    let mut bad_normals = pyramid();
    bad_normals.normals.pop();
    let mut nan = pyramid();
    nan.positions[2][1] = f32::NAN;
    for (m, needle) in [(bad_index, "triangle 6"), (bad_normals, "4 normals for 5 vertices"), (nan, "vertex 2 is not finite")] {
        let p = d.join("x.ply");
        let e = io::write_mesh_ply(&p, &m, PlyFormat::BinaryLittleEndian).unwrap_err();
        assert!(message(&e).contains(needle), "{e}");
        assert!(!p.exists());
    }
    assert!(d.names().is_empty());
}

#[test]
fn ply_reader_accepts_other_tools_files() {
    // ASCII, double positions, float colours with alpha, an extra vertex property, a quad
    // and a triangle, a face property, an extra element, comments and obj_info
    let ascii = "ply\nformat ascii 1.0\ncomment made by hand\nobj_info x\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\nproperty float confidence\nproperty float red\nproperty float green\nproperty float blue\nproperty float alpha\nelement face 2\nproperty uchar flags\nproperty list uint uint vertex_index\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n0 0 0 0.5 1 0 0 1\n1 0 0 0.5 0 1 0 1\n1 1 0 0.5 0 0 1 1\n0 1 0.25 0.5 0.5 0.5 0.5 1\n7 4 0 1 2 3\n0 3 0 2 3\n0 1\n";
    let m = io::parse_ply(ascii.as_bytes()).unwrap();
    assert_eq!(m.positions, vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.25]]);
    assert_eq!(m.colors, vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [128, 128, 128]]);
    assert!(m.normals.is_empty());
    assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);

    // binary big-endian, int indices with a short count, a point cloud without faces
    let mut be = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list ushort int vertex_indices\nend_header\n".to_vec();
    for (i, p) in [[1.5f32, 2.0, -3.0], [0.0, 1.0, 0.0], [4.0, 0.0, 0.5]].iter().enumerate() {
        for v in p {
            be.extend_from_slice(&v.to_be_bytes());
        }
        be.extend_from_slice(&[i as u8, 2 * i as u8, 3 * i as u8]);
    }
    be.extend_from_slice(&3u16.to_be_bytes());
    for i in [2i32, 1, 0] {
        be.extend_from_slice(&i.to_be_bytes());
    }
    let m = io::parse_ply(&be).unwrap();
    assert_eq!(m.positions[0], [1.5, 2.0, -3.0]);
    assert_eq!(m.colors[2], [2, 4, 6]);
    assert_eq!(m.triangles, vec![[2, 1, 0]]);

    let d = TempDir::new("plyp");
    let pts = [[0.0f32, 1.0, 2.0], [3.0, 4.0, 5.0]];
    io::write_points_ply(d.join("p.ply"), &pts, &[], &[[9, 8, 7], [6, 5, 4]], PlyFormat::BinaryLittleEndian, "test cloud").unwrap();
    let cloud = io::read_ply(d.join("p.ply")).unwrap();
    assert_eq!(cloud.positions, pts.to_vec());
    assert_eq!(cloud.colors, vec![[9, 8, 7], [6, 5, 4]]);
    assert!(cloud.triangles.is_empty());
}

#[test]
fn ply_reader_errors_say_what_is_wrong() {
    let d = TempDir::new("plye");
    let good = {
        io::write_mesh_ply(d.join("g.ply"), &pyramid(), PlyFormat::BinaryLittleEndian).unwrap();
        std::fs::read(d.join("g.ply")).unwrap()
    };
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (b"solid stl\n".to_vec(), "not a PLY file"),
        (good[..good.len() - 5].to_vec(), "truncated"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec(), "ends before"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n".to_vec(), "no 'x', 'y' and 'z'"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n3 0 0 4\n".to_vec(), "past the 1 vertices"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 zero 0\n".to_vec(), "'zero' is not a number"),
        (b"ply\nformat binary_middle_endian 1.0\nend_header\n".to_vec(), "unknown PLY format"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n".to_vec(), "no 'end_header'"),
    ];
    for (i, (bytes, needle)) in cases.into_iter().enumerate() {
        let p = d.join(&format!("bad{i}.ply"));
        std::fs::write(&p, &bytes).unwrap();
        expect_dataset_err(io::read_ply(&p), &format!("bad{i}.ply"), needle);
    }
    assert!(matches!(io::read_ply(d.join("missing.ply")), Err(Error::Io { .. })));
}

/// The header's counts are the file's word, not trusted: the two inputs the fuzzer
/// (tests/fuzz_readers.rs) found. A vertex count of 2^32 with four vertices of data asked for a
/// 51 GB allocation up front (the process aborted); an element without properties and a count
/// of 10^12 looped 10^12 times (a hang). Now the first is the truncation error it is, with no
/// more memory than the file, and the second holds no bytes and is skipped at once.
#[test]
fn ply_header_counts_are_not_trusted() {
    let huge = b"ply\nformat ascii 1.0\nelement vertex 4294967296\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n";
    let e = io::parse_ply(huge).unwrap_err();
    assert!(e.contains("ends before"), "{e}");
    let mut binary = b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
    binary.extend([0u8; 24]);
    assert!(io::parse_ply(&binary).unwrap_err().contains("truncated"));
    let empty = b"ply\nformat ascii 1.0\nelement thing 1000000000000\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n";
    let m = io::parse_ply(empty).unwrap();
    assert_eq!(m.positions, vec![[1.0, 2.0, 3.0]]);
}

// ------------------------------------------------------------------------------- camera

const CAMERA: &str = "# a camera\nfx 525.5\nfy 520\ncx = 319.5\ncy: 239.5  # centre\n\nwidth 640\nheight 480\ndepth_scale 1000\nbaseline 0.12\n";

#[test]
fn camera_file_reads_writes_and_defaults() {
    let c = camera::parse_camera_file(CAMERA, Path::new("camera.txt")).unwrap();
    assert_eq!(c.intrinsics, Intrinsics { fx: 525.5, fy: 520.0, cx: 319.5, cy: 239.5, width: 640, height: 480 });
    assert_eq!((c.depth_scale, c.baseline), (1000.0, Some(0.12)));
    let minimal = camera::parse_camera_file("fx 1\nfy 2\ncx 3\ncy 4\nwidth 5\nheight 6\n", Path::new("c")).unwrap();
    assert_eq!((minimal.depth_scale, minimal.baseline), (camera::DEFAULT_DEPTH_SCALE, None));
    let d = TempDir::new("cam");
    let odd = CameraFile { intrinsics: Intrinsics { fx: 1.0 / 3.0, fy: 0.1 + 0.2, cx: -1e-7, cy: 12345.678, width: 7, height: 9 }, depth_scale: 5000.0, baseline: None };
    camera::write_camera_file(d.join("camera.txt"), &odd).unwrap();
    assert_eq!(camera::read_camera_file(d.join("camera.txt")).unwrap(), odd);
}

#[test]
fn camera_file_errors_name_the_line_and_key() {
    let base = "fx 525\nfy 525\ncx 319.5\ncy 239.5\nwidth 640\nheight 480\n";
    let cases = [
        (base.replace("height 480\n", ""), "missing height"),
        (base.replace("fx 525\nfy 525\n", ""), "missing fx, fy"),
        (format!("{base}focal 3\n"), "line 7: unknown key 'focal'"),
        (format!("{base}fx 3\n"), "line 7: 'fx' is given twice"),
        (base.replace("cx 319.5", "cx three"), "line 3: 'cx' value 'three' is not a number"),
        (base.replace("cy 239.5", "cy nan"), "line 4: 'cy' value 'nan' is not finite"),
        (base.replace("fx 525", "fx -525"), "line 1: 'fx' must be positive"),
        (base.replace("width 640", "width 640.5"), "line 5: 'width' must be a whole number"),
        (base.replace("height 480", "height 0"), "line 6: 'height' must be positive"),
        (base.replace("fy 525", "fy"), "line 2: 'fy' has no value"),
        (format!("{base}depth_scale 0\n"), "'depth_scale' must be positive"),
        (format!("{base}baseline -0.1\n"), "'baseline' must be positive"),
    ];
    for (text, needle) in cases {
        let e = camera::parse_camera_file(&text, Path::new("seq/camera.txt")).unwrap_err();
        match &e {
            Error::Dataset { path, message } => {
                assert_eq!(path, Path::new("seq/camera.txt"));
                assert!(message.contains(needle), "'{message}' should contain '{needle}'");
            }
            other => panic!("{other:?}"),
        }
    }
    let d = TempDir::new("camx");
    expect_dataset_err(camera::read_camera_file(d.join("camera.txt")), "camera.txt", "cannot read");
}

#[test]
fn middlebury_calib_parses_and_explains() {
    let text = "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\ncam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\ndoffs=131.111\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=280\nisint=0\nvmin=31\nvmax=257\n";
    let c = camera::parse_middlebury_calib(text).unwrap();
    assert_eq!((c.fx, c.fy, c.cx, c.cy, c.doffs), (3997.684, 3997.684, 1176.728, 1011.728, 131.111));
    assert!((c.baseline - 0.193001).abs() < 1e-15);
    assert_eq!((c.width, c.height, c.ndisp), (Some(2964), Some(1988), Some(280)));
    let k = camera::calib_intrinsics(&c).unwrap();
    assert_eq!((k.width, k.height, k.fx), (2964, 1988, 3997.684));
    let cam = c.stereo_camera();
    assert_eq!((cam.focal_px, cam.cx, cam.doffs), (3997.684f32, Some(1176.728f32), 131.111f32));
    // the stereo datasets' parser is the same one
    assert_eq!(drnet_wgpu::datasets::parse_middlebury_calib(text), Some(cam));
    for (t, needle) in [
        ("baseline=1\n", "no 'cam0"),
        ("cam0=[1 0 2; 0 1 3]\nbaseline=5\n", "not a 3x3 matrix"),
        ("cam0=[1 0 2; 0 1 3; 0 0 x]\nbaseline=5\n", "not a 3x3 matrix of numbers"),
        ("cam0=[0 0 2; 0 1 3; 0 0 1]\nbaseline=5\n", "focal lengths must be positive"),
        ("cam0=[1 0 2; 0 1 3; 0 0 1]\n", "no 'baseline='"),
        ("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline=-3\n", "must be positive"),
        ("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline=3\nwidth=12.5\n", "'width=12.5' is not a positive whole number"),
        ("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline=3\ndoffs=abc\n", "'doffs=abc' is not a finite number"),
    ] {
        let e = camera::parse_middlebury_calib(t).unwrap_err();
        assert!(e.contains(needle), "'{e}' should contain '{needle}'");
    }
    let no_size = camera::parse_middlebury_calib("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline=3\n").unwrap();
    assert!(camera::calib_intrinsics(&no_size).is_err());
}

// --------------------------------------------------------------------------- trajectory

fn wavy_trajectory(n: usize) -> Vec<StampedPose> {
    (0..n)
        .map(|i| {
            let s = i as f64 * 0.37;
            let q = [s.sin() * 0.3, (1.7 * s).cos() * 0.2, 0.1 + 0.05 * s, 1.0];
            StampedPose { timestamp: 1305031102.175304 + i as f64 * 0.0333, pose: Pose::from_quaternion([s.cos(), 0.5 * s, (2.0 * s).sin() - 0.2], q).unwrap() }
        })
        .collect()
}

#[test]
fn pose_quaternion_round_trip() {
    for p in wavy_trajectory(40) {
        let q = p.pose.quaternion();
        assert!(q[3] >= 0.0);
        assert!(((q.iter().map(|v| v * v).sum::<f64>()) - 1.0).abs() < 1e-12);
        let back = Pose::from_quaternion(p.pose.t, q).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                assert!((back.r[i][j] - p.pose.r[i][j]).abs() < 1e-12);
            }
        }
    }
    // q and -q are the same rotation; 180 degree turns about each axis take the other branches
    for q in [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.6, -0.8]] {
        let p = Pose::from_quaternion([0.0; 3], q).unwrap();
        let back = Pose::from_quaternion([0.0; 3], p.quaternion()).unwrap();
        assert!(p.r.iter().flatten().zip(back.r.iter().flatten()).all(|(a, b)| (a - b).abs() < 1e-12), "{q:?}");
    }
}

#[test]
fn tum_trajectory_write_read_round_trip() {
    let d = TempDir::new("tum");
    let traj = wavy_trajectory(25);
    trajectory::write_tum(d.join("t.txt"), &traj).unwrap();
    let back = trajectory::read_tum(d.join("t.txt")).unwrap();
    assert_eq!(back.len(), traj.len());
    for (a, b) in traj.iter().zip(&back) {
        assert_eq!(a.timestamp, b.timestamp);
        assert_eq!(a.pose.t, b.pose.t);
        // the file holds the quaternion; rotation -> quaternion -> rotation is exact to rounding
        let (qa, qb) = (a.pose.quaternion(), b.pose.quaternion());
        assert!(qa.iter().zip(&qb).all(|(x, y)| (x - y).abs() < 1e-15), "{qa:?} vs {qb:?}");
    }
    // a TUM line as the benchmark ships it, with comments and commas
    let t = trajectory::parse_tum("# ground truth\n\n1305031102.1758 1.3405 0.6266 1.6575 0.6574 0.6126 -0.2949 -0.3248 # first\n1305031102.1858,1.3,0.6,1.6,0,0,0,1\n", Path::new("g")).unwrap();
    assert_eq!(t.len(), 2);
    assert_eq!(t[0].timestamp, 1305031102.1758);
    assert_eq!(t[1].pose, Pose { r: Pose::IDENTITY.r, t: [1.3, 0.6, 1.6] });
}

#[test]
fn tum_trajectory_errors() {
    let p = Path::new("traj.txt");
    for (text, needle) in [
        ("1 2 3 4 5 6 7\n", "line 1: 7 values"),
        ("# c\n1 2 3 4 0 0 0 1 9\n", "line 2: 9 values"),
        ("1 2 x 4 0 0 0 1\n", "'x' is not a number"),
        ("1 2 3 nan 0 0 0 1\n", "tz is nan, a pose must be finite"),
        ("1 2 3 4 0 inf 0 1\n", "qy is inf"),
        ("1 2 3 4 0 0 0 0\n", "quaternion (0, 0, 0, 0) is zero"),
    ] {
        let e = trajectory::parse_tum(text, p).unwrap_err();
        assert!(message(&e).contains(needle), "'{e}' should contain '{needle}'");
        assert!(message(&e).starts_with("traj.txt"), "{e}");
    }
    let mut bad = wavy_trajectory(2);
    bad[1].pose.t[0] = f64::NAN;
    let d = TempDir::new("tumw");
    assert!(trajectory::write_tum(d.join("x.txt"), &bad).is_err());
    assert!(d.names().is_empty());
}

#[test]
fn association_by_nearest_timestamp() {
    // rgb at 30 Hz, depth offset by a few ms, one depth frame with no partner within 20 ms
    let rgb = [0.0, 0.033, 0.066, 0.1, 0.133];
    let depth = [0.004, 0.031, 0.07, 0.2, 0.128];
    assert_eq!(trajectory::associate(&depth, &rgb, 0.02), vec![(0, 0), (1, 1), (2, 2), (4, 4)]);
    // each timestamp is used once: the closer pair wins
    assert_eq!(trajectory::associate(&[1.0, 1.01], &[1.008], 0.02), vec![(1, 0)]);
    // unsorted input, exact ties broken by index, max_dt inclusive
    assert_eq!(trajectory::associate(&[3.0, 1.0, 2.0], &[2.0, 3.0, 1.0], 0.0), vec![(0, 1), (1, 2), (2, 0)]);
    assert_eq!(trajectory::associate(&[1.0], &[1.5], 0.5), vec![(0, 0)]);
    assert!(trajectory::associate(&[1.0], &[1.5], 0.49).is_empty());
}

#[test]
fn ate_is_zero_after_a_rigid_motion_and_exact_for_a_scaled_path() {
    let gt = wavy_trajectory(30);
    let motion = Pose::from_quaternion([0.4, -2.0, 0.7], [0.2, -0.4, 0.1, 0.9]).unwrap();
    let moved: Vec<StampedPose> = gt.iter().map(|p| StampedPose { timestamp: p.timestamp + 0.001, pose: motion.compose(&p.pose) }).collect();
    let a = trajectory::ate(&moved, &gt, trajectory::DEFAULT_MAX_DT).unwrap();
    assert_eq!(a.pairs, 30);
    assert!(a.rmse < 1e-12 && a.max < 1e-12, "{a:?}");
    // the alignment found is the inverse of the motion
    let inv = motion.inverse().matrix();
    for i in 0..4 {
        for j in 0..4 {
            assert!((a.alignment[i][j] - inv[i][j]).abs() < 1e-9, "{:?} vs {inv:?}", a.alignment);
        }
    }
    // positions scaled by (1 + s) about their centroid: the best rigid alignment is the
    // identity, so the ATE is s times the RMS distance to the centroid
    let s = 0.03;
    let n = gt.len() as f64;
    let mut c = [0.0; 3];
    for p in &gt {
        for (ck, tk) in c.iter_mut().zip(p.pose.t) {
            *ck += tk / n;
        }
    }
    let scaled: Vec<StampedPose> = gt
        .iter()
        .map(|p| {
            let mut q = *p;
            q.pose.t = [0, 1, 2].map(|k| c[k] + (1.0 + s) * (p.pose.t[k] - c[k]));
            q
        })
        .collect();
    let rms = (gt.iter().map(|p| (0..3).map(|k| (p.pose.t[k] - c[k]).powi(2)).sum::<f64>()).sum::<f64>() / n).sqrt();
    let a = trajectory::ate(&scaled, &gt, 0.0).unwrap();
    assert!((a.rmse - s * rms).abs() < 1e-12, "{} vs {}", a.rmse, s * rms);
    // too few matches is an error that says why
    let e = trajectory::ate(&gt[..2], &gt, 0.02).unwrap_err();
    assert!(message(&e).contains("only 2 estimated poses match"), "{e}");
}

// -------------------------------------------------------------------------------- RGB-D

/// Writes a 64x48 synthetic sequence of `n` frames.
fn small_sequence(d: &TempDir, n: usize) -> std::path::PathBuf {
    let root = d.join("seq");
    let poses = table_orbit().poses(n, 30.0, 100.0).unwrap();
    write_sequence(&root, &table_scene(), &default_intrinsics(64, 48), &poses, 5000.0, 2e-4, |_, _| {}).unwrap();
    root
}

#[test]
fn rgbd_sequence_opens_and_loads_frames_lazily() {
    let d = TempDir::new("rgbd");
    let root = small_sequence(&d, 4);
    let seq = RgbdSequence::open(&root, &RgbdOptions::default()).unwrap();
    assert_eq!(seq.len(), 4);
    assert_eq!(seq.camera.intrinsics, default_intrinsics(64, 48));
    assert_eq!(seq.camera.depth_scale, 5000.0);
    assert_eq!((seq.dropped_without_rgb, seq.dropped_without_pose), (0, 0));
    let gt = trajectory::read_tum(root.join("groundtruth.txt")).unwrap();
    assert_eq!(seq.trajectory(), gt);
    let scene = table_scene();
    for (i, f) in seq.iter().enumerate() {
        let f = f.unwrap();
        assert_eq!((f.index, f.timestamp), (i, gt[i].timestamp));
        let view = scene.render(&seq.camera.intrinsics, &gt[i].pose);
        // depth = the render quantised to 1/5000 m; colour = the render in 8 bits
        for (a, b) in f.depth.data.iter().zip(&view.depth.data) {
            let q = (*b as f64 * 5000.0).round() / 5000.0;
            assert!((*a as f64 - q).abs() < 1e-6, "{a} vs {b}");
        }
        assert!(f.depth.data.iter().any(|z| *z > 0.0) && f.depth.data.contains(&0.0));
        let c = f.color.unwrap();
        for (a, b) in c.data.iter().zip(&view.color.data) {
            assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6);
        }
    }
    // the depth scale can be overridden
    let half = RgbdSequence::open(&root, &RgbdOptions { depth_scale: Some(2500.0), ..Default::default() }).unwrap();
    let (a, b) = (seq.frame(1).unwrap().depth, half.frame(1).unwrap().depth);
    assert!(a.data.iter().zip(&b.data).all(|(x, y)| (2.0 * x - y).abs() < 1e-5));
}

#[test]
fn rgbd_association_poses_override_and_depth_only() {
    let d = TempDir::new("rgbda");
    let root = small_sequence(&d, 5);
    // depth 5 ms after rgb, one rgb frame missing: that depth frame is dropped
    let rgb_txt = std::fs::read_to_string(root.join("rgb.txt")).unwrap();
    let depth_txt = std::fs::read_to_string(root.join("depth.txt")).unwrap();
    let shifted: String = depth_txt
        .lines()
        .map(|l| match l.split_once(' ') {
            Some((t, p)) if !l.starts_with('#') => format!("{} {p}\n", t.parse::<f64>().unwrap() + 0.005),
            _ => format!("{l}\n"),
        })
        .collect();
    std::fs::write(root.join("depth.txt"), shifted).unwrap();
    let without_third: String = rgb_txt.lines().enumerate().filter(|(i, _)| *i != 4).map(|(_, l)| format!("{l}\n")).collect();
    std::fs::write(root.join("rgb.txt"), without_third).unwrap();
    let seq = RgbdSequence::open(&root, &RgbdOptions::default()).unwrap();
    assert_eq!((seq.len(), seq.dropped_without_rgb), (4, 1));
    let gt = trajectory::read_tum(root.join("groundtruth.txt")).unwrap();
    let kept: Vec<usize> = vec![0, 1, 3, 4];
    for (f, &i) in seq.frames.iter().zip(&kept) {
        assert_eq!(f.pose, Some(gt[i].pose));
        assert_eq!(f.rgb.as_ref().unwrap().0, gt[i].timestamp);
        assert!((f.timestamp - gt[i].timestamp - 0.005).abs() < 1e-9);
    }
    // a 3 ms window matches nothing
    expect_dataset_err(RgbdSequence::open(&root, &RgbdOptions { max_dt: 0.003, ..Default::default() }), "rgb.txt", "no colour frame is within");
    // --poses: a trajectory with only two poses keeps two frames
    trajectory::write_tum(d.join("two.txt"), &[gt[0], gt[3]]).unwrap();
    let two = RgbdSequence::open(&root, &RgbdOptions { poses: Some(d.join("two.txt")), ..Default::default() }).unwrap();
    assert_eq!((two.len(), two.dropped_without_pose), (2, 2));
    assert_eq!(two.pose_source.as_deref(), Some(d.join("two.txt").as_path()));
    // no rgb.txt: depth-only frames
    std::fs::remove_file(root.join("rgb.txt")).unwrap();
    let depth_only = RgbdSequence::open(&root, &RgbdOptions::default()).unwrap();
    assert_eq!(depth_only.len(), 5);
    assert!(depth_only.frame(0).unwrap().color.is_none());
}

#[test]
fn rgbd_bad_inputs_give_clear_errors() {
    let d = TempDir::new("rgbde");
    let root = small_sequence(&d, 3);
    let open = || RgbdSequence::open(&root, &RgbdOptions::default());
    let depth0 = root.join(std::fs::read_to_string(root.join("depth.txt")).unwrap().lines().nth(2).unwrap().split(' ').nth(1).unwrap());
    let rgb1 = root.join(std::fs::read_to_string(root.join("rgb.txt")).unwrap().lines().nth(3).unwrap().split(' ').nth(1).unwrap());
    let backup = |p: &Path| std::fs::read(p).unwrap();

    // missing frame: found when opening
    let saved = backup(&depth0);
    std::fs::remove_file(&depth0).unwrap();
    expect_dataset_err(open(), depth0.file_name().unwrap().to_str().unwrap(), "missing frame (1 listed frame files are missing)");
    // unreadable frame: found when loading it
    std::fs::write(&depth0, b"not a png at all").unwrap();
    let seq = open().unwrap();
    expect_dataset_err(seq.frame(0), depth0.file_name().unwrap().to_str().unwrap(), "unreadable frame");
    // 8-bit depth
    io::write_rgb8_png(&depth0, 64, 48, &vec![7u8; 64 * 48 * 3]).unwrap();
    expect_dataset_err(open().unwrap().frame(0), depth0.file_name().unwrap().to_str().unwrap(), "depth must be a 16-bit grey PNG");
    // wrong size depth
    rgbd::write_depth_png(&depth0, &FloatMap::filled(32, 48, 1.0), 5000.0).unwrap();
    expect_dataset_err(open().unwrap().frame(0), depth0.file_name().unwrap().to_str().unwrap(), "depth image is 32x48 but the camera is 64x48");
    std::fs::write(&depth0, saved).unwrap();
    // wrong size colour
    let saved = backup(&rgb1);
    io::write_rgb8_png(&rgb1, 64, 40, &vec![7u8; 64 * 40 * 3]).unwrap();
    let seq = open().unwrap();
    assert!(seq.frame(0).is_ok());
    expect_dataset_err(seq.frame(1), rgb1.file_name().unwrap().to_str().unwrap(), "colour image is 64x40 but the camera is 64x48");
    std::fs::write(&rgb1, saved).unwrap();

    // bad camera file: each failure names the key
    let cam = std::fs::read_to_string(root.join("camera.txt")).unwrap();
    for (text, needle) in [
        (cam.replace("fx ", "focal "), "unknown key 'focal'"),
        (cam.replace("width 64\n", ""), "missing width"),
        (cam.replace("fy 52.5", "fy -1"), "'fy' must be positive"),
        (cam.replace("depth_scale 5000", "depth_scale many"), "'depth_scale' value 'many' is not a number"),
    ] {
        std::fs::write(root.join("camera.txt"), &text).unwrap();
        expect_dataset_err(open(), "camera.txt", needle);
    }
    std::fs::remove_file(root.join("camera.txt")).unwrap();
    expect_dataset_err(open(), "camera.txt", "no camera file");
    std::fs::write(root.join("camera.txt"), &cam).unwrap();

    // non-finite pose
    let gt = std::fs::read_to_string(root.join("groundtruth.txt")).unwrap();
    let mut lines: Vec<String> = gt.lines().map(String::from).collect();
    let mut tok: Vec<String> = lines[3].split(' ').map(String::from).collect();
    tok[2] = "NaN".into();
    lines[3] = tok.join(" ");
    std::fs::write(root.join("groundtruth.txt"), lines.join("\n")).unwrap();
    expect_dataset_err(open(), "groundtruth.txt", "line 4: ty is NaN, a pose must be finite");
    // no poses at all
    std::fs::remove_file(root.join("groundtruth.txt")).unwrap();
    expect_dataset_err(open(), "seq", "no poses");
    let tracked = RgbdSequence::open(&root, &RgbdOptions { require_poses: false, ..Default::default() }).unwrap();
    assert!(tracked.frames.iter().all(|f| f.pose.is_none()) && tracked.len() == 3);
    expect_dataset_err(RgbdSequence::open(&root, &RgbdOptions { poses: Some(d.join("nope.txt")), ..Default::default() }), "nope.txt", "no such trajectory");
    // poses whose timestamps match no frame
    trajectory::write_tum(root.join("groundtruth.txt"), &[StampedPose { timestamp: 5.0, pose: Pose::IDENTITY }]).unwrap();
    expect_dataset_err(open(), "groundtruth.txt", "no pose is within 0.02 s");
    std::fs::write(root.join("groundtruth.txt"), gt).unwrap();
    assert!(open().is_ok());

    // lists
    let depth_txt = std::fs::read_to_string(root.join("depth.txt")).unwrap();
    std::fs::write(root.join("depth.txt"), format!("{depth_txt}12.5\n")).unwrap();
    expect_dataset_err(open(), "depth.txt", "line 6: expected 'timestamp path', found 1 values");
    std::fs::write(root.join("depth.txt"), format!("{depth_txt}soon depth/x.png\n")).unwrap();
    expect_dataset_err(open(), "depth.txt", "timestamp 'soon' is not a finite number");
    std::fs::write(root.join("depth.txt"), "# nothing\n").unwrap();
    expect_dataset_err(open(), "depth.txt", "lists no frames");
    std::fs::remove_file(root.join("depth.txt")).unwrap();
    expect_dataset_err(open(), "depth.txt", "no depth list");
    expect_dataset_err(RgbdSequence::open(d.join("none"), &RgbdOptions::default()), "none", "not a folder");
}

#[test]
fn depth_png_values_round_and_drop_what_does_not_fit() {
    assert_eq!(rgbd::depth_png_value(1.0, 5000.0), 5000);
    assert_eq!(rgbd::depth_png_value(0.00011, 5000.0), 1);
    assert_eq!(rgbd::depth_png_value(0.00009, 5000.0), 0, "rounds to 0: no depth");
    assert_eq!(rgbd::depth_png_value(13.107, 5000.0), 65535);
    assert_eq!(rgbd::depth_png_value(13.2, 5000.0), 0, "past 16 bits: dropped, not clamped");
    assert_eq!(rgbd::depth_png_value(f32::INFINITY, 5000.0), 0);
    assert_eq!(rgbd::depth_png_value(-1.0, 5000.0), 0);
    let d = TempDir::new("dpng");
    let m = FloatMap::new(3, 2, vec![0.0, 1.0, 2.5, 0.1234, f32::NAN, 6.0]).unwrap();
    rgbd::write_depth_png(d.join("d.png"), &m, 1000.0).unwrap();
    let back = rgbd::read_depth_png(d.join("d.png"), 1000.0, Some((3, 2))).unwrap();
    assert_eq!(back.data, vec![0.0, 1.0, 2.5, 0.123, 0.0, 6.0]);
}
