//! Mesh metrics with exact answers: the point-triangle distance by hand, the BVH against
//! brute force, identical / offset / half-missing meshes, point clouds, JSON and text.

use drnet_wgpu::fusion::geom::{closest_point_triangle, dist2};
use drnet_wgpu::fusion::metrics::{evaluate, evaluate_meshes, sample_surface, MeshMetrics, MetricOptions, TriangleBvh};
use drnet_wgpu::fusion::Mesh;
use drnet_wgpu::io::{write_mesh_ply, PlyFormat};

mod common;
use common::{rng, TempDir};
use rand::Rng;

/// The square [x0, x1] x [0, 1] at height z, cut into n x n cells.
fn square(x0: f32, x1: f32, z: f32, n: usize) -> Mesh {
    let mut m = Mesh::default();
    for j in 0..=n {
        for i in 0..=n {
            m.positions.push([x0 + (x1 - x0) * i as f32 / n as f32, j as f32 / n as f32, z]);
        }
    }
    let at = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    for j in 0..n {
        for i in 0..n {
            m.triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            m.triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    m
}

/// A cube of half side h about the origin: 8 corner vertices, 12 triangles facing out.
fn cube(h: f32) -> Mesh {
    let positions = (0..8).map(|i| [if i & 1 == 0 { -h } else { h }, if i & 2 == 0 { -h } else { h }, if i & 4 == 0 { -h } else { h }]).collect();
    let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let triangles = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    Mesh { positions, triangles, ..Default::default() }
}

fn opts(tau: f64) -> MetricOptions {
    MetricOptions { tau, ..Default::default() }
}

#[test]
fn point_triangle_distance_by_hand() {
    let (a, b, c) = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
    for (p, want) in [
        ([0.2, 0.2, 1.0], [0.2, 0.2, 0.0]),   // face
        ([-1.0, -1.0, 0.5], a),               // vertex regions
        ([2.0, -1.0, 0.0], b),
        ([-0.5, 3.0, 0.0], c),
        ([0.5, -1.0, 3.0], [0.5, 0.0, 0.0]),  // edge ab
        ([-2.0, 0.25, 0.0], [0.0, 0.25, 0.0]), // edge ac
        ([1.0, 1.0, -2.0], [0.5, 0.5, 0.0]),  // edge bc
    ] {
        let q = closest_point_triangle(p, a, b, c);
        assert!(dist2(q, want) < 1e-24, "{p:?}: {q:?} vs {want:?}");
    }
    // degenerate triangles: a segment and a point
    let q = closest_point_triangle([0.5, 1.0, 0.0], [0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]);
    assert!(dist2(q, [0.5, 0.0, 0.0]) < 1e-24, "{q:?}");
    assert_eq!(closest_point_triangle([3.0, 4.0, 5.0], [1.0; 3], [1.0; 3], [1.0; 3]), [1.0; 3]);
}

#[test]
fn bvh_finds_what_brute_force_finds() {
    let mut g = rng(5);
    let tris: Vec<[[f64; 3]; 3]> = (0..3000)
        .map(|_| {
            let c = [g.gen_range(-1.0..1.0), g.gen_range(-1.0..1.0), g.gen_range(-1.0..1.0)];
            let mut t = [c; 3];
            for v in t.iter_mut().skip(1) {
                for x in v.iter_mut() {
                    *x += g.gen_range(-0.05..0.05);
                }
            }
            t
        })
        .collect();
    let bvh = TriangleBvh::new(tris.clone());
    assert_eq!(bvh.len(), 3000);
    for _ in 0..400 {
        let p = [g.gen_range(-1.5..1.5), g.gen_range(-1.5..1.5), g.gen_range(-1.5..1.5)];
        let (mut best, mut id) = (f64::INFINITY, 0);
        for (i, t) in tris.iter().enumerate() {
            let d = dist2(p, closest_point_triangle(p, t[0], t[1], t[2]));
            if d < best {
                best = d;
                id = i;
            }
        }
        let n = bvh.nearest(p).unwrap();
        assert_eq!(n.distance, best.sqrt());
        assert_eq!(n.triangle as usize, id);
    }
    assert!(TriangleBvh::new(vec![]).nearest([0.0; 3]).is_none());
}

#[test]
fn identical_meshes_score_perfectly() {
    let m = square(0.0, 1.0, 0.0, 8);
    let r = evaluate_meshes(&m, &m, &opts(0.005)).unwrap();
    assert_eq!(r.point_to_plane_rmse_m, 0.0);
    assert!(r.accuracy_m < 1e-9 && r.completeness_m < 1e-9, "{r:?}");
    assert_eq!((r.precision, r.recall, r.f_score), (1.0, 1.0, 1.0));
    // samples: 1 m^2 at 4 per tau^2
    assert_eq!(r.gt_samples, 160_000);
    assert_eq!(r.recon_samples, 160_000);
}

#[test]
fn an_offset_mesh_scores_its_offset() {
    let delta = 0.003f32;
    let gt = square(0.0, 1.0, 0.0, 4);
    let recon = square(0.0, 1.0, delta, 3);
    let d = delta as f64;
    let r = evaluate_meshes(&recon, &gt, &opts(0.005)).unwrap();
    assert!((r.point_to_plane_rmse_m - d).abs() < 1e-12, "{}", r.point_to_plane_rmse_m);
    assert!((r.accuracy_m - d).abs() < 1e-9 && (r.completeness_m - d).abs() < 1e-9, "{r:?}");
    assert_eq!((r.precision, r.recall, r.f_score), (1.0, 1.0, 1.0));
    let r = evaluate_meshes(&recon, &gt, &opts(0.002)).unwrap();
    assert_eq!((r.precision, r.recall, r.f_score), (0.0, 0.0, 0.0));
    // a cube grown by delta on every side: its corners are delta from the nearest face
    // planes (delta * sqrt(3) from the corners), so the point-to-plane RMSE is delta
    let r = evaluate_meshes(&cube(0.1 + delta), &cube(0.1), &opts(0.005)).unwrap();
    let grown = (0.1f32 + delta) as f64 - 0.1f32 as f64; // delta as the f32 vertices hold it
    assert!((r.point_to_plane_rmse_m - grown).abs() < 1e-12, "{}", r.point_to_plane_rmse_m);
    assert!(r.accuracy_m >= d - 1e-9 && r.accuracy_m < 1.1 * d, "{}", r.accuracy_m);
}

#[test]
fn a_half_missing_mesh_has_half_the_recall() {
    // recon covers x in [0, 0.5] of the GT unit square: a GT point at x > 0.5 is x - 0.5
    // from it, so recall at tau is 0.5 + tau, precision 1, completeness the mean of
    // max(0, x - 0.5) = 0.125
    let tau = 0.01;
    let gt = square(0.0, 1.0, 0.0, 10);
    let recon = square(0.0, 0.5, 0.0, 5);
    let r = evaluate_meshes(&recon, &gt, &opts(tau)).unwrap();
    assert_eq!(r.gt_samples, 40_000);
    let sigma = (0.51f64 * 0.49 / 40_000.0).sqrt();
    assert!((r.recall - (0.5 + tau)).abs() < 4.0 * sigma, "recall {}", r.recall);
    assert_eq!(r.precision, 1.0);
    assert!((r.completeness_m - 0.125).abs() < 0.003, "{}", r.completeness_m);
    let f = 2.0 * r.recall / (1.0 + r.recall);
    assert!((r.f_score - f).abs() < 1e-12);
    assert!(r.point_to_plane_rmse_m < 1e-9);
}

#[test]
fn point_clouds_are_scored_by_their_points() {
    let gt = square(0.0, 1.0, 0.0, 4);
    // the GT's 25 vertices raised by 1 mm, no faces
    let mut cloud = gt.clone();
    cloud.triangles.clear();
    for p in cloud.positions.iter_mut() {
        p[2] = 0.001;
    }
    let r = evaluate_meshes(&cloud, &gt, &opts(0.005)).unwrap();
    assert_eq!(r.recon_samples, 25);
    assert!((r.accuracy_m - 0.001).abs() < 1e-9 && r.precision == 1.0);
    // GT samples are up to half a cell diagonal (0.177 m) from the nearest point
    assert!(r.completeness_m > 0.05 && r.recall < 0.05, "{r:?}");
}

#[test]
fn figures_repeat_and_do_not_depend_on_threads() {
    let gt = square(0.0, 1.0, 0.0, 6);
    let mut recon = square(0.1, 0.9, 0.0, 7);
    let mut g = rng(3);
    for p in recon.positions.iter_mut() {
        p[2] = g.gen_range(-0.004..0.004);
    }
    let a = evaluate_meshes(&recon, &gt, &MetricOptions { threads: 1, ..opts(0.003) }).unwrap();
    let b = evaluate_meshes(&recon, &gt, &MetricOptions { threads: 2, ..opts(0.003) }).unwrap();
    assert_eq!(a, b);
    let c = evaluate_meshes(&recon, &gt, &MetricOptions { seed: 2, ..opts(0.003) }).unwrap();
    assert_ne!(a.recall, c.recall, "another seed draws other samples");
    assert_eq!(a.point_to_plane_rmse_m, c.point_to_plane_rmse_m, "vertices are not sampled");
    let s1 = sample_surface(&gt, 100, 9);
    assert_eq!(s1, sample_surface(&gt, 100, 9));
    assert!(s1.iter().all(|p| (0.0..=1.0).contains(&p[0]) && (0.0..=1.0).contains(&p[1]) && p[2] == 0.0));
}

#[test]
fn json_and_text_carry_every_figure_with_its_threshold() {
    let d = TempDir::new("metr");
    let gt = square(0.0, 1.0, 0.0, 2);
    let recon = square(0.0, 1.0, 0.001, 2);
    write_mesh_ply(d.join("gt.ply"), &gt, PlyFormat::BinaryLittleEndian).unwrap();
    write_mesh_ply(d.join("r.ply"), &recon, PlyFormat::Ascii).unwrap();
    let m: MeshMetrics = evaluate(d.join("r.ply"), d.join("gt.ply"), &opts(0.002)).unwrap();
    let v = serde_json::to_value(&m).unwrap();
    for key in ["tau_m", "point_to_plane_rmse_m", "accuracy_m", "completeness_m", "precision", "recall", "f_score", "recon_vertices", "gt_samples", "samples_per_m2", "seed"] {
        assert!(v.get(key).is_some(), "{key} in {v}");
    }
    assert_eq!(v["tau_m"], 0.002);
    let text = m.to_string();
    for needle in ["point-to-plane RMSE", "1.000 mm", "precision @ 2.00 mm", "recall    @ 2.00 mm", "F-score   @ 2.00 mm", "100.00 %"] {
        assert!(text.contains(needle), "'{needle}' in\n{text}");
    }
}

#[test]
fn bad_metric_inputs_are_errors() {
    let gt = square(0.0, 1.0, 0.0, 2);
    let mut no_faces = gt.clone();
    no_faces.triangles.clear();
    let e = evaluate_meshes(&gt, &no_faces, &opts(0.01)).unwrap_err();
    assert!(e.to_string().contains("ground-truth mesh has no triangles"), "{e}");
    assert!(evaluate_meshes(&Mesh::default(), &gt, &opts(0.01)).unwrap_err().to_string().contains("no vertices"));
    assert!(evaluate_meshes(&gt, &gt, &opts(0.0)).is_err());
    assert!(evaluate_meshes(&gt, &gt, &opts(f64::NAN)).is_err());
    let mut nan = gt.clone();
    nan.positions[3][0] = f32::NAN;
    assert!(evaluate_meshes(&nan, &gt, &opts(0.01)).unwrap_err().to_string().contains("vertex 3 is not finite"));
    let d = TempDir::new("metre");
    assert!(matches!(evaluate(d.join("r.ply"), d.join("g.ply"), &opts(0.01)), Err(drnet_wgpu::Error::Io { .. })));
}

/// The plane 0.5 x - z + 2 = 0 (turned about 27 degrees about y) seen by a 48x36 camera: its exact
/// depth and its unit normal, facing the camera.
fn tilted_plane() -> (Vec<f32>, Vec<[f32; 3]>, drnet_wgpu::fusion::Intrinsics) {
    let k = drnet_wgpu::fusion::Intrinsics { fx: 40.0, fy: 40.0, cx: 23.5, cy: 17.5, width: 48, height: 36 };
    let depth = (0..48 * 36).map(|i| (2.0 / (1.0 - 0.5 * ((i % 48) as f64 - k.cx) / k.fx)) as f32).collect();
    let l = 1.25f32.sqrt();
    (depth, vec![[0.5 / l, 0.0, -1.0 / l]; 48 * 36], k)
}

/// The normal error of a depth map: the exact depth of a plane gives its normal (filtered or
/// not), seeded noise gives a larger error that the filter lowers, a mask restricts the pixels,
/// wrong sizes are errors.
#[test]
fn normal_error_of_a_depth_map() {
    use drnet_wgpu::fusion::metrics::normal_error;
    use drnet_wgpu::fusion::icp::IcpParams;
    let (depth, gt, k) = tilted_plane();
    let filter = IcpParams { depth_min: 0.3, depth_max: 5.0, ..IcpParams::default() };
    let raw = normal_error(&depth, &gt, &k, None, None).unwrap();
    let filtered = normal_error(&depth, &gt, &k, None, Some(&filter)).unwrap();
    // the last column and row have no right / lower neighbour
    assert_eq!(raw.pixels, 47 * 35);
    println!("exact plane: raw {raw:?}, filtered {filtered:?}");
    assert!(raw.mean_deg < 0.01 && raw.within_10_deg == 1.0, "{raw:?}");
    // the filter's window is cut at the image's edge, which bends the depth there: the median
    // stays near 0, the outermost pixels are off
    assert!(filtered.median_deg < 0.05 && filtered.within_10_deg > 0.95, "{filtered:?}");
    let mut r = rng(7);
    let noisy: Vec<f32> = depth.iter().map(|z| z + 0.01 * r.gen_range(-1.0f32..1.0)).collect();
    let raw_n = normal_error(&noisy, &gt, &k, None, None).unwrap();
    let filtered_n = normal_error(&noisy, &gt, &k, None, Some(&filter)).unwrap();
    println!("1 cm noise: raw {raw_n:?}, filtered {filtered_n:?}");
    assert!(raw_n.mean_deg > 5.0 && filtered_n.mean_deg < raw_n.mean_deg, "{raw_n:?} {filtered_n:?}");
    let left_half: Vec<bool> = (0..depth.len()).map(|i| i % 48 < 24).collect();
    assert_eq!(normal_error(&depth, &gt, &k, Some(&left_half), None).unwrap().pixels, 24 * 35);
    let mut no_gt = gt.clone();
    no_gt[0] = [f32::NAN; 3];
    assert_eq!(normal_error(&depth, &no_gt, &k, None, None).unwrap().pixels, 47 * 35 - 1);
    assert_eq!(normal_error(&vec![0.0; depth.len()], &gt, &k, None, None).unwrap().pixels, 0);
    assert!(normal_error(&depth[1..], &gt, &k, None, None).is_err());
    assert!(normal_error(&depth, &gt, &k, Some(&left_half[1..]), None).is_err());
}

/// The part of a mesh a view saw: a square in front of the camera is kept, the same square
/// behind it (hidden) and one behind the camera are not, nor is anything past `depth_max`.
#[test]
fn visible_part_keeps_what_a_view_saw() {
    use drnet_wgpu::fusion::metrics::visible_part;
    use drnet_wgpu::fusion::Pose;
    let k = drnet_wgpu::fusion::Intrinsics { fx: 40.0, fy: 40.0, cx: 23.5, cy: 17.5, width: 48, height: 36 };
    // the camera looks along +z from (0.5, 0.5, 0): the unit square at z = 2 fills its middle
    let pose = Pose { t: [0.5, 0.5, 0.0], ..Pose::IDENTITY };
    let front = square(0.0, 1.0, 2.0, 4);
    let depth: Vec<f32> = (0..48 * 36)
        .map(|i| {
            let (x, y) = (((i % 48) as f64 - k.cx) / k.fx * 2.0, ((i / 48) as f64 - k.cy) / k.fy * 2.0);
            if x.abs() <= 0.5 && y.abs() <= 0.5 { 2.0 } else { 0.0 }
        })
        .collect();
    let mut scene = front.clone();
    for (z, _) in [(3.0, "hidden"), (-2.0, "behind the camera")] {
        let m = square(0.0, 1.0, z, 4);
        let base = scene.positions.len() as u32;
        scene.positions.extend(&m.positions);
        scene.triangles.extend(m.triangles.iter().map(|t| t.map(|i| i + base)));
    }
    let seen = visible_part(&scene, &[(&depth, pose)], &k, 0.01, 5.0);
    assert_eq!(seen.triangles, front.triangles, "only the front square");
    assert_eq!(seen.positions.len(), scene.positions.len(), "vertices are kept, faces selected");
    assert!(visible_part(&scene, &[(&depth, pose)], &k, 0.01, 1.5).triangles.is_empty());
}
