//! The fusion subcommands end to end: eval-mesh scores meshes with exact answers and writes
//! its JSON; bad input gives one `error:` line and exit code 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use drnet_wgpu::fusion::Mesh;
use drnet_wgpu::io::{ply::write_mesh_ply, PlyFormat};

const BIN: &str = env!("CARGO_BIN_EXE_drnet-wgpu");

fn temp_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-fusion-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    Command::new(BIN).args(args).output().expect("run drnet-wgpu")
}

fn fails(o: &Output, code: i32, needle: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(code), "stderr: {err}");
    assert!(err.starts_with("error:") && err.trim_end().lines().count() == 1, "not one error line: {err}");
    assert!(err.contains(needle), "'{needle}' missing from: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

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
