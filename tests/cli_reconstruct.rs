//! `drnet-wgpu reconstruct` end to end: a tiny synthetic stereo video through the default
//! weights, tracking and fusion into a mesh near the scene (the confidence mask on by default,
//! and off by its flags); a synthetic RGB-D sequence tracked
//! (`--rgbd`); bad input (missing right image, mismatched sizes, bad calibration, no frames)
//! one error line with exit code 2. `cargo test --release --test cli_reconstruct -- --nocapture`
//! prints the figures.

use std::path::Path;

use drnet_synthetic::{default_intrinsics, room_path, room_scene, write_sequence, write_stereo_sequence, StereoRender};
use drnet_wgpu::io::read_pfm_map;

mod common;
use common::cli::{fails, run, temp_dir};

/// The room along a steady 6-degree arc (2.2 cm a frame), 128x96, a 0.4 m baseline: disparities
/// 11-32 px, inside what the default weights answer well.
fn stereo_video(dir: &Path, frames: usize) {
    let k = default_intrinsics(128, 96);
    let poses = room_path(0.1).steady().poses(frames, 30.0, 0.0).unwrap();
    write_stereo_sequence(dir, &room_scene(), &k, 0.4, &poses, &StereoRender::default(), 2e-4, |_, _| {}).unwrap();
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Three frames through the network (default weights), tracked from the first frame's pose and
/// fused: every output written, the trajectory error reported, and the mesh near the room. The
/// bound comes from the depth the network gave (saved with --save-depth, against the exact
/// depth): fusion averages the frames' depth, so the median distance of the mesh to the exact
/// surface is at most the median depth error (a distance along the ray is at least the distance
/// to the surface) plus a voxel for the marching cubes and the tracking.
#[test]
fn reconstruct_turns_a_stereo_video_into_a_mesh_near_the_scene() {
    let d = temp_dir("stereo");
    let seq = d.join("seq");
    stereo_video(&seq, 3);
    let (out, json) = (d.join("out"), d.join("r.json"));
    let o = run(&[&"reconstruct", &seq, &"--voxel", &"0.02", &"--out", &out, &"--save-depth", &"--json", &json]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}\n{stdout}", String::from_utf8_lossy(&o.stderr));
    for want in ["3 frames: 3 fused, 0 skipped", "frames/s", "network", "tracking (ICP)", "integration", "raycast", "trajectory error (ATE"] {
        assert!(stdout.contains(want), "'{want}' missing:\n{stdout}");
    }
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["fused"].as_u64(), Some(3), "{j}");
    assert!(j["ms_per_frame"]["network"].as_f64().unwrap() > 0.0, "{j}");
    let ate = j["ate"]["rmse"].as_f64().unwrap();
    let traj = drnet_wgpu::fusion::trajectory::read_tum(out.join("trajectory.txt")).unwrap();
    assert_eq!(traj.len(), 3);
    let preview = image::open(out.join("preview.png")).unwrap().to_rgb8();
    assert_eq!(preview.dimensions(), (128, 96));
    // the network's depth against the exact depth
    let mut depth_err = Vec::new();
    for i in 0..3 {
        let got = image::open(out.join("depth").join(format!("{i:06}.png"))).unwrap().to_luma16();
        let gt = read_pfm_map(seq.join("gt/depth").join(format!("{i:06}.pfm"))).unwrap();
        for (g, t) in got.pixels().zip(&gt.data) {
            if g.0[0] > 0 && t.is_finite() {
                depth_err.push((g.0[0] as f64 / 5000.0 - *t as f64).abs());
            }
        }
    }
    let depth_med = median(depth_err.clone());
    let mesh = drnet_wgpu::io::read_ply(out.join("mesh.ply")).unwrap();
    assert!(mesh.triangle_count() > 1000, "{} triangles", mesh.triangle_count());
    let scene = room_scene();
    let dist: Vec<f64> = mesh.positions.iter().map(|p| scene.closest_point(p.map(|v| v as f64)).distance).collect();
    let mesh_med = median(dist);
    println!("3 frames at 128x96: depth error median {:.1} mm over {} pixels; mesh distance median {:.1} mm; ATE {:.1} mm", depth_med * 1e3, depth_err.len(), mesh_med * 1e3, ate * 1e3);
    assert!(mesh_med <= depth_med + 0.02, "mesh median {mesh_med} m over the depth's {depth_med} m + a voxel");
    // tracking on the network's depth: within the depth's own error
    assert!(ate < depth_med, "ATE {ate} m");
    // the network's confidence masks and weights by default; without it more pixels are fused
    let p = &j["params"];
    assert_eq!(p["confidence_mask"].as_f64(), Some(drnet_wgpu::fusion::depth::STEREO_CONFIDENCE_MASK as f64), "{p}");
    assert_eq!(p["confidence_weight"].as_bool(), Some(true), "{p}");
    let (plain, plain_json) = (d.join("plain"), d.join("plain.json"));
    let o = run(&[&"reconstruct", &seq, &"--voxel", &"0.02", &"--out", &plain, &"--save-depth", &"--json", &plain_json, &"--no-confidence-mask", &"--no-confidence-weight"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&plain_json).unwrap()).unwrap();
    assert_eq!((j["params"]["confidence_mask"].is_null(), j["params"]["confidence_weight"].as_bool()), (true, Some(false)), "{j}");
    let fused = |dir: &Path| -> usize {
        (0..3).map(|i| image::open(dir.join("depth").join(format!("{i:06}.png"))).unwrap().to_luma16().pixels().filter(|g| g.0[0] > 0).count()).sum()
    };
    let (masked, all) = (fused(&out), fused(&plain));
    // the left-right check masks more
    let (lr, lr_json) = (d.join("lr"), d.join("lr.json"));
    let o = run(&[&"reconstruct", &seq, &"--voxel", &"0.02", &"--out", &lr, &"--save-depth", &"--json", &lr_json, &"--lr-check", &"1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&lr_json).unwrap()).unwrap();
    assert_eq!(j["params"]["lr_check_px"].as_f64(), Some(1.0), "{j}");
    let checked = fused(&lr);
    println!("fused pixels: {masked} with the confidence mask, {all} without, {checked} with the left-right check too");
    assert!(masked < all, "the confidence mask fused {masked} pixels, none fewer than the {all} without it");
    assert!(checked < masked, "the left-right check fused {checked} pixels, none fewer than the {masked} without it");
}

/// A TUM RGB-D folder (exact depth) tracked with --rgbd: the trajectory to the exact one within
/// 3 mm (tests/fusion_reconstruct.rs derives it) and the mesh's RMSE within half a 2 cm voxel
/// (the bulk of a fused surface within a fraction of a voxel, docs/fusion.md).
#[test]
fn reconstruct_tracks_an_rgbd_sequence() {
    let d = temp_dir("rgbd");
    let seq = d.join("seq");
    let k = default_intrinsics(128, 96);
    let poses = room_path(0.1).steady().poses(5, 30.0, 0.0).unwrap();
    write_sequence(&seq, &room_scene(), &k, &poses, 5000.0, 2e-4, |_, _| {}).unwrap();
    let (out, json) = (d.join("out"), d.join("r.json"));
    let o = run(&[&"reconstruct", &seq, &"--rgbd", &"--voxel", &"0.02", &"--out", &out, &"--json", &json]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["fused"].as_u64(), Some(5), "{j}");
    let ate = j["ate"]["rmse"].as_f64().unwrap();
    let m = run(&[&"eval-mesh", &out.join("mesh.ply"), &seq.join("gt_mesh.ply"), &"--tau", &"0.02", &"--json", &d.join("m.json")]);
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("m.json")).unwrap()).unwrap();
    let rmse = m["point_to_plane_rmse_m"].as_f64().unwrap();
    println!("--rgbd 5 frames at 128x96, 2 cm voxels: ATE {:.2} mm, mesh RMSE {:.2} mm", ate * 1e3, rmse * 1e3);
    assert!(ate < 3e-3, "ATE {ate}");
    assert!(rmse < 0.01, "RMSE {rmse}");
    // with --use-poses the groundtruth is fused as given: no tracking, no ATE
    let o = run(&[&"reconstruct", &seq, &"--rgbd", &"--use-poses", &"--voxel", &"0.02", &"--out", &out, &"--json", &json]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!((j["tracking"].as_bool(), j["ate"].is_null()), (Some(false), true), "{j}");
}

#[test]
fn reconstruct_bad_input_is_one_error_line() {
    let d = temp_dir("errors");
    let seq = d.join("seq");
    stereo_video(&seq, 2);
    let out = d.join("out");
    // no frames
    let empty = d.join("empty");
    std::fs::create_dir_all(empty.join("left")).unwrap();
    std::fs::create_dir_all(empty.join("right")).unwrap();
    std::fs::copy(seq.join("camera.txt"), empty.join("camera.txt")).unwrap();
    fails(&run(&[&"reconstruct", &empty, &"--out", &out]), 2, "no frames");
    fails(&run(&[&"reconstruct", &d.join("nothing"), &"--out", &out]), 2, "not a folder");
    // a missing right image
    std::fs::remove_file(seq.join("right/000001.png")).unwrap();
    fails(&run(&[&"reconstruct", &seq, &"--out", &out]), 2, "missing right image");
    // a right image of another size
    image::RgbImage::new(64, 48).save(seq.join("right/000001.png")).unwrap();
    fails(&run(&[&"reconstruct", &seq, &"--out", &out]), 2, "64x48");
    std::fs::copy(seq.join("right/000000.png"), seq.join("right/000001.png")).unwrap();
    // a camera file without a baseline, one with a bad value, a bad calib.txt
    let cam = std::fs::read_to_string(seq.join("camera.txt")).unwrap();
    let no_baseline: String = cam.lines().filter(|l| !l.starts_with("baseline")).map(|l| format!("{l}\n")).collect();
    std::fs::write(seq.join("camera.txt"), &no_baseline).unwrap();
    fails(&run(&[&"reconstruct", &seq, &"--out", &out]), 2, "baseline");
    std::fs::write(seq.join("camera.txt"), cam.replace("fx 105", "fx -105")).unwrap();
    fails(&run(&[&"reconstruct", &seq, &"--out", &out]), 2, "fx");
    std::fs::remove_file(seq.join("camera.txt")).unwrap();
    std::fs::write(seq.join("calib.txt"), "cam0=[105 0 63.5; 0 105 47.5]\nbaseline=400\n").unwrap();
    fails(&run(&[&"reconstruct", &seq, &"--out", &out]), 2, "cam0");
    // a Middlebury calib.txt is read (and then the poses file must match the frames)
    std::fs::write(seq.join("calib.txt"), "cam0=[105 0 63.5; 0 105 47.5; 0 0 1]\ndoffs=0\nbaseline=400\n").unwrap();
    let poses = std::fs::read_to_string(seq.join("poses.txt")).unwrap();
    std::fs::write(seq.join("poses.txt"), poses.lines().take(3).map(|l| format!("{l}\n")).collect::<String>()).unwrap();
    fails(&run(&[&"reconstruct", &seq, &"--out", &out]), 2, "1 poses for 2 frames");
    std::fs::remove_file(seq.join("calib.txt")).unwrap();
    fails(&run(&[&"reconstruct", &seq, &"--out", &out]), 2, "no camera file");
    // bad flags
    fails(&run(&[&"reconstruct", &seq, &"--every", &"0"]), 2, "--every");
    fails(&run(&[&"reconstruct", &seq, &"--occlusion-threshold", &"2"]), 2, "--occlusion-threshold");
    fails(&run(&[&"reconstruct", &seq, &"--confidence-threshold", &"1.5"]), 2, "--confidence-threshold");
    fails(&run(&[&"reconstruct", &seq, &"--confidence-threshold", &"0.3", &"--no-confidence-mask"]), 2, "--no-confidence-mask");
    fails(&run(&[&"reconstruct", &seq, &"--rgbd", &"--no-confidence-weight"]), 2, "--rgbd");
    fails(&run(&[&"reconstruct", &seq, &"--lr-check=-1"]), 2, "--lr-check");
    fails(&run(&[&"reconstruct", &seq, &"--voxel", &"0"]), 2, "voxel");
}
