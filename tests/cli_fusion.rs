//! The fusion subcommands end to end: eval-mesh scores meshes with exact answers and writes
//! its JSON; bad input gives one `error:` line and exit code 2.

use std::path::Path;

use drnet_wgpu::fusion::Mesh;
use drnet_wgpu::io::{ply::write_mesh_ply, PlyFormat};

mod common;
use common::cli::{fails, run, temp_dir};

/// An axis-aligned cube of half-side `h` centred at `c`, wound outwards.
fn cube(c: [f32; 3], h: f32) -> Mesh {
    let mut m = Mesh::default();
    for i in 0..8u32 {
        let s = |b: u32| if i & b != 0 { h } else { -h };
        m.positions.push([c[0] + s(1), c[1] + s(2), c[2] + s(4)]);
    }
    // faces as corner quads, counter-clockwise seen from outside
    for q in [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]] {
        m.triangles.push([q[0], q[1], q[2]]);
        m.triangles.push([q[0], q[2], q[3]]);
    }
    m
}

#[test]
fn eval_mesh_scores_a_grown_cube_by_its_growth() {
    let d = temp_dir("eval-mesh");
    let (gt, recon, json) = (d.join("gt.ply"), d.join("recon.ply"), d.join("m.json"));
    write_mesh_ply(&gt, &cube([0.1, -0.2, 1.0], 0.25), PlyFormat::BinaryLittleEndian).unwrap();
    // every vertex of the grown cube is a corner 1 mm outside the planes of the GT's faces
    // that meet at its nearest point: point-to-plane RMSE 1 mm exactly
    write_mesh_ply(&recon, &cube([0.1, -0.2, 1.0], 0.251), PlyFormat::BinaryLittleEndian).unwrap();
    let o = run(&[&"eval-mesh", &recon, &gt, &"--tau", &"0.005", &"--json", &json]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    for want in ["RMSE", "tau", "F-score"] {
        assert!(stdout.to_lowercase().contains(&want.to_lowercase()), "'{want}' missing:\n{stdout}");
    }
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let f = |k: &str| j[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {j}"));
    assert_eq!(f("tau_m"), 0.005);
    assert!((f("point_to_plane_rmse_m") - 1e-3).abs() < 1e-6, "{j}");
    // surface samples: 1 mm off a face, up to sqrt(2) / sqrt(3) mm near edges and corners
    assert!(f("accuracy_m") >= 1e-3 - 1e-6 && f("accuracy_m") < 1.05e-3, "{j}");
    assert!(f("completeness_m") >= 1e-3 - 1e-6 && f("completeness_m") < 1.05e-3, "{j}");
    // within tau = 5 mm everywhere: precision = recall = F = 1
    assert_eq!(f("precision"), 1.0);
    assert_eq!(f("recall"), 1.0);
    assert_eq!(f("f_score"), 1.0);
    assert_eq!(j["recon"].as_str(), Some(recon.to_str().unwrap()));
    // identical meshes: zero distances
    let o = run(&[&"eval-mesh", &gt, &gt, &"--json", &json]);
    assert!(o.status.success());
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(j["point_to_plane_rmse_m"].as_f64().unwrap() < 1e-6, "{j}");
}

#[test]
fn eval_mesh_bad_input_is_one_error_line() {
    let d = temp_dir("eval-mesh-errors");
    let gt = d.join("gt.ply");
    write_mesh_ply(&gt, &cube([0.0; 3], 0.1), PlyFormat::BinaryLittleEndian).unwrap();
    fails(&run(&[&"eval-mesh", &d.join("missing.ply"), &gt]), 2, "missing.ply");
    std::fs::write(d.join("junk.ply"), b"not a ply").unwrap();
    fails(&run(&[&"eval-mesh", &d.join("junk.ply"), &gt]), 2, "junk.ply");
    fails(&run(&[&"eval-mesh", &gt, &gt, &"--tau", &"0"]), 2, "--tau");
    fails(&run(&[&"eval-mesh", &gt, &gt, &"--json", &d.join("gt.ply").join("x.json")]), 1, "--json");
}

/// A small synthetic TUM RGB-D sequence of the table scene (exact depth, poses and GT mesh).
fn write_sequence(dir: &Path, frames: usize) {
    use drnet_synthetic::{default_intrinsics, table_orbit, table_scene, write_sequence};
    let k = default_intrinsics(160, 120);
    let poses = table_orbit().poses(frames, 30.0, 1000.0).unwrap();
    write_sequence(dir, &table_scene(), &k, &poses, 5000.0, 2e-4, |_, _| {}).unwrap();
}

#[test]
fn fuse_turns_a_sequence_into_a_mesh_the_metrics_score() {
    let d = temp_dir("fuse");
    let seq = d.join("seq");
    write_sequence(&seq, 6);
    let out = d.join("out");
    let json = d.join("fuse.json");
    let o = run(&[&"fuse", &seq, &"--voxel", &"0.01", &"--out", &out, &"--points", &"--json", &json]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}\n{stdout}", String::from_utf8_lossy(&o.stderr));
    for want in ["fused 6 frames", "frames/s", "integrate", "raycast", "marching cubes", "device memory", "triangles"] {
        assert!(stdout.contains(want), "'{want}' missing:\n{stdout}");
    }
    let mesh = drnet_wgpu::io::read_ply(out.join("mesh.ply")).unwrap();
    assert!(mesh.triangle_count() > 1000, "{} triangles", mesh.triangle_count());
    assert_eq!(mesh.normals.len(), mesh.vertex_count());
    assert_eq!(mesh.colors.len(), mesh.vertex_count());
    assert_eq!(drnet_wgpu::io::read_ply(out.join("points.ply")).unwrap().vertex_count(), mesh.vertex_count());
    let traj = drnet_wgpu::fusion::trajectory::read_tum(out.join("trajectory.txt")).unwrap();
    assert_eq!(traj.len(), 6);
    let preview = image::open(out.join("preview.png")).unwrap().to_rgb8();
    assert_eq!(preview.dimensions(), (160, 120));
    assert!(preview.pixels().filter(|p| p.0[0] > 0).count() > 160 * 120 / 4, "the preview is mostly empty");
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["frames"].as_u64(), Some(6));
    assert_eq!(j["blocks"]["not_allocated"].as_u64(), Some(0));
    assert!(j["ms_per_frame"]["integrate"].as_f64().unwrap() > 0.0, "{j}");
    assert!(j["memory"]["device_peak_bytes"].as_u64().unwrap() > 0, "{j}");
    assert_eq!(j["mesh"]["triangles"].as_u64(), Some(mesh.triangle_count() as u64));
    // scored against the exact ground truth: at 1 cm voxels the surface is within a fraction
    // of a voxel (the bound is the truncation band plus a voxel, as the reference's test derives)
    let m = run(&[&"eval-mesh", &out.join("mesh.ply"), &seq.join("gt_mesh.ply"), &"--tau", &"0.01", &"--json", &d.join("m.json")]);
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("m.json")).unwrap()).unwrap();
    let rmse = m["point_to_plane_rmse_m"].as_f64().unwrap();
    eprintln!("fuse 160x120, 6 frames, 1 cm voxels: RMSE {rmse:.2e} m, F@1cm {}", m["f_score"]);
    assert!(rmse < 0.05, "RMSE {rmse} m over the truncation band + a voxel");
    assert!(m["precision"].as_f64().unwrap() > 0.9, "{m}");
}

#[test]
fn fuse_bad_input_is_one_error_line_and_a_full_budget_warns() {
    let d = temp_dir("fuse-errors");
    let seq = d.join("seq");
    write_sequence(&seq, 2);
    let out = d.join("out");
    fails(&run(&[&"fuse", &d.join("no-such-seq"), &"--out", &out]), 2, "no-such-seq");
    fails(&run(&[&"fuse", &seq, &"--out", &out, &"--voxel", &"0"]), 2, "voxel");
    fails(&run(&[&"fuse", &seq, &"--out", &out, &"--voxel", &"0.01", &"--truncation", &"0.001"]), 2, "truncation");
    fails(&run(&[&"fuse", &seq, &"--out", &out, &"--blocks", &"0"]), 2, "budget");
    fails(&run(&[&"fuse", &seq, &"--out", &out, &"--every", &"0"]), 2, "--every");
    // a bad camera file
    let bad = d.join("bad-camera");
    copy_dir(&seq, &bad);
    std::fs::write(bad.join("camera.txt"), "fx 525\nfy 525\ncx 80\n").unwrap();
    fails(&run(&[&"fuse", &bad, &"--out", &out]), 2, "camera.txt");
    // a non-finite pose
    let nan = d.join("nan-pose");
    copy_dir(&seq, &nan);
    let gt = std::fs::read_to_string(nan.join("groundtruth.txt")).unwrap();
    let line = gt.lines().find(|l| !l.starts_with('#')).unwrap().to_string();
    let mut f: Vec<String> = line.split_whitespace().map(String::from).collect();
    f[1] = "nan".into();
    std::fs::write(nan.join("groundtruth.txt"), gt.replace(&line, &f.join(" "))).unwrap();
    fails(&run(&[&"fuse", &nan, &"--out", &out]), 2, "groundtruth.txt");
    // a depth frame of the wrong size
    let small = d.join("small-depth");
    copy_dir(&seq, &small);
    let depth = std::fs::read_dir(small.join("depth")).unwrap().next().unwrap().unwrap().path();
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(80, 60).save(&depth).unwrap();
    fails(&run(&[&"fuse", &small, &"--out", &out]), 2, "depth");
    // a budget too small for the scene: it fuses what fits and says how much it could not
    let o = run(&[&"fuse", &seq, &"--out", &out, &"--voxel", &"0.01", &"--blocks", &"8"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let all = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(all.contains("budget") && all.contains("not allocated"), "{all}");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}
