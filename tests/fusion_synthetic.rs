//! The synthetic scenes: rendering against hand-computed cases, the exact closest point,
//! the ground-truth mesh and its bound, the camera path, the written sequence.

use drnet_wgpu::fusion::geom::{add, dot, norm, scale, sub};
use drnet_wgpu::fusion::metrics::{sample_surface, surface_area, TriangleBvh};
use drnet_synthetic::{
    default_intrinsics, look_at, table_orbit, table_scene, write_sequence, Object, Pattern, Scene, Solid, Texture, TABLE_ORIGIN,
};
use drnet_wgpu::fusion::{Intrinsics, Pose};
use std::f64::consts::PI;

mod common;
use common::{rng, TempDir};
use rand::Rng;

fn grey() -> Texture {
    Texture { a: [0.2, 0.3, 0.4], b: [0.9, 0.8, 0.7], period: 0.05, pattern: Pattern::Checker3 }
}

fn one(solid: Solid) -> Scene {
    Scene { objects: vec![Object { name: "it".into(), solid, texture: grey() }], support: None }
}

fn cam(w: u32, h: u32, f: f64) -> Intrinsics {
    Intrinsics { fx: f, fy: f, cx: (w as f64 - 1.0) / 2.0, cy: (h as f64 - 1.0) / 2.0, width: w, height: h }
}

#[test]
fn a_plane_at_known_distance_gives_exact_depth() {
    // the face z = 0.75 of a large box, seen by the identity camera
    let scene = one(Solid::Box { center: [0.0, 0.0, 1.75], yaw: 0.0, half: [10.0, 10.0, 1.0] });
    let k = cam(40, 30, 30.0);
    let v = scene.render(&k, &Pose::IDENTITY);
    assert!(v.depth.data.iter().all(|&z| z == 0.75), "every pixel at exactly 0.75 m");
    assert!(v.normal.iter().all(|n| *n == [0.0, 0.0, -1.0]));
    assert!(v.object.iter().all(|&o| o == 0));
    // colour is the texture at the hit point
    let p = [(3.0 - k.cx) / k.fx * 0.75, (5.0 - k.cy) / k.fy * 0.75, 0.75];
    let c = scene.objects[0].texture.color(p);
    let got = &v.color.data[(5 * 40 + 3) * 3..(5 * 40 + 3) * 3 + 3];
    for i in 0..3 {
        assert!((got[i] as f64 - c[i]).abs() < 1e-6);
    }
    // a turned camera: depth of the plane z_world = 0.75 is 0.75 / (R ray).z along each ray
    let pose = look_at([0.1, -0.2, 0.0], [0.4, 0.1, 1.0], [0.0, -1.0, 0.0]).unwrap();
    let v = scene.render(&k, &pose);
    for y in 0..30 {
        for x in 0..40 {
            let ray = [(x as f64 - k.cx) / k.fx, (y as f64 - k.cy) / k.fy, 1.0];
            let want = 0.75 / pose.rotate(ray)[2];
            let got = v.depth.data[y * 40 + x] as f64;
            assert!((got - want).abs() <= 1e-7 * want, "({x}, {y}): {got} vs {want}");
        }
    }
}

#[test]
fn a_sphere_silhouette_has_the_tangent_cone_radius() {
    // sphere of radius R at distance D on the optical axis: its outline in the image is the
    // circle of radius f R / sqrt(D^2 - R^2) about the principal point
    let (r, dist, f) = (0.2, 1.5, 100.0);
    let scene = one(Solid::Sphere { center: [0.0, 0.0, dist], radius: r });
    let k = cam(101, 101, f);
    let v = scene.render(&k, &Pose::IDENTITY);
    let rpx = f * r / (dist * dist - r * r).sqrt();
    assert!((rpx * rpx - 180.99).abs() < 0.01, "the outline falls between pixel centres (r^2 = {})", rpx * rpx);
    let mut hits = 0;
    for y in 0..101 {
        for x in 0..101 {
            let (dx, dy) = (x as f64 - 50.0, y as f64 - 50.0);
            let inside = dx * dx + dy * dy < rpx * rpx;
            let i = y * 101 + x;
            assert_eq!(v.object[i] == 0, inside, "pixel ({x}, {y})");
            if inside {
                hits += 1;
                // the hit lies on the sphere, its normal points from the centre to it
                let z = v.depth.data[i] as f64;
                let p = [dx / f * z, dy / f * z, z];
                assert!((norm(sub(p, [0.0, 0.0, dist])) - r).abs() < 1e-6);
                let n = v.normal[i];
                let want = scale(sub(p, [0.0, 0.0, dist]), 1.0 / r);
                assert!((0..3).all(|c| (n[c] as f64 - want[c]).abs() < 1e-5));
            } else {
                assert_eq!(v.depth.data[i], 0.0);
                assert!(v.normal[i][0].is_nan());
            }
        }
    }
    assert_eq!(hits, (-13i32..=13).flat_map(|a| (-13i32..=13).map(move |b| a * a + b * b)).filter(|&q| q <= 180).count());
    assert!((v.depth.data[50 * 101 + 50] as f64 - (dist - r)).abs() < 1e-7);
    assert_eq!(v.normal[50 * 101 + 50], [0.0, 0.0, -1.0]);
}

#[test]
fn cylinder_and_turned_box_hits_by_hand() {
    // a cylinder (axis z) seen from the side along +y: the ray through the principal point
    // hits the side at distance 1 - r; a ray from above hits the cap
    let scene = one(Solid::Cylinder { center: [0.0, 1.0, 0.0], radius: 0.1, half_height: 0.2 });
    let side = look_at([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]).unwrap();
    let (s, n, o) = scene.intersect(side.t, side.rotate([0.0, 0.0, 1.0])).unwrap();
    assert_eq!(o, 0);
    assert!((s - 0.9).abs() < 1e-12 && (n[1] + 1.0).abs() < 1e-12);
    let (s, n, _) = scene.intersect([0.05, 1.0, 1.0], [0.0, 0.0, -1.0]).unwrap();
    assert!((s - 0.8).abs() < 1e-12 && n == [0.0, 0.0, 1.0]);
    assert!(scene.intersect([0.11, 1.0, 1.0], [0.0, 0.0, -1.0]).is_none());
    assert!(scene.intersect([0.0, 0.0, 0.25], [0.0, 1.0, 0.0]).is_none(), "passes over the cap");
    // a box turned by 45 degrees, seen along +x: the near edge is at distance 2 - sqrt(2) h
    let h = 0.1;
    let scene = one(Solid::Box { center: [2.0, 0.0, 0.0], yaw: PI / 4.0, half: [h, h, h] });
    let (s, n, _) = scene.intersect([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]).unwrap();
    assert!((s - (2.0 - 2f64.sqrt() * h)).abs() < 1e-12);
    assert!(n[0] < 0.0 && (n[0].abs() - 0.5f64.sqrt()).abs() < 1e-12);
    let (s, _, _) = scene.intersect([2.0, -1.0, 0.0], [0.0, 1.0, 0.0]).unwrap();
    assert!((s - (1.0 - 2f64.sqrt() * h)).abs() < 1e-12);
}

#[test]
fn closest_point_hand_cases_and_signed_distance() {
    let s = table_scene();
    let check = |p: [f64; 3], want: [f64; 3], d: f64, sd: f64| {
        // the points below are relative to the table top's centre
        let (p, want) = (add(p, TABLE_ORIGIN), add(want, TABLE_ORIGIN));
        let c = s.closest_point(p);
        assert!(norm(sub(c.point, want)) < 1e-12, "{p:?}: {:?} vs {want:?}", c.point);
        assert!((c.distance - d).abs() < 1e-12, "{p:?}: {} vs {d}", c.distance);
        assert!((s.signed_distance(p) - sd).abs() < 1e-12);
    };
    // above a table corner, above the cube's top, beside the cylinder, inside the sphere
    check([0.45, -0.35, 0.01], [0.45, -0.35, 0.0], 0.01, 0.01);
    check([0.17, -0.12, 0.11], [0.17, -0.12, 0.09], 0.02, 0.02);
    check([-0.02, -0.17, 0.1], [-0.05, -0.17, 0.1], 0.03, 0.03);
    check([0.16, 0.14, 0.1], [0.16, 0.14, 0.14], 0.04, -0.04);
    // past the table's edge: its side face
    check([0.55, 0.0, -0.01], [0.5, 0.0, -0.01], 0.05, 0.05);
    // just above the table beside the box, nearer the box side than the table? the table top
    // at 5 mm, the box far away
    check([0.3, 0.3, 0.005], [0.3, 0.3, 0.0], 0.005, 0.005);
}

#[test]
fn rendered_points_lie_on_the_surface_with_its_normal() {
    let s = table_scene();
    let k = default_intrinsics(80, 60);
    for pose in table_orbit().poses(5, 30.0, 0.0).unwrap() {
        let v = s.render(&k, &pose.pose);
        let (mut hits, mut same_normal) = (0, 0);
        for y in 0..60 {
            for x in 0..80 {
                let i = y * 80 + x;
                let z = v.depth.data[i] as f64;
                if z == 0.0 {
                    continue;
                }
                hits += 1;
                let p = pose.pose.apply(k.unproject(x as f64, y as f64, z));
                let c = s.closest_point(p);
                assert!(c.distance < 2e-6, "pixel ({x}, {y}) is {} m off the surface", c.distance);
                let n = pose.pose.rotate(v.normal[i].map(|a| a as f64));
                if dot(n, c.normal) > 1.0 - 1e-6 && c.object as i32 == v.object[i] {
                    same_normal += 1;
                }
            }
        }
        assert!(hits > 1000);
        // all but pixels on an edge (where two faces are equally near)
        assert!(same_normal as f64 >= 0.99 * hits as f64, "{same_normal} of {hits}");
    }
}

#[test]
fn ground_truth_mesh_is_within_its_bound_and_winds_outwards() {
    let s = table_scene();
    let gt = s.ground_truth_mesh(5e-5, 0.05).unwrap();
    let m = &gt.mesh;
    // the bound is below 0.05 voxel at 2 mm voxels, and not trivially zero
    assert!(gt.error_bound < 0.05 * 0.002 && gt.error_bound > 1e-5, "{}", gt.error_bound);
    assert!(m.vertex_count() == m.normals.len() && m.vertex_count() == m.colors.len());
    // vertices are on the surface, but for those on a chord of a round footprint's polygon
    let on = m.positions.iter().filter(|p| s.closest_point(p.map(|a| a as f64)).distance < 1e-7).count();
    assert!(on as f64 > 0.99 * m.vertex_count() as f64, "{on} of {}", m.vertex_count());
    // mesh -> surface within the bound
    for p in sample_surface(m, 20_000, 7) {
        let d = s.closest_point(p).distance;
        assert!(d <= gt.error_bound + 1e-9, "{p:?} is {d} from the surface, bound {}", gt.error_bound);
    }
    // surface -> mesh within the bound (rendered points are surface points)
    let bvh = TriangleBvh::from_mesh(m);
    let k = default_intrinsics(64, 48);
    for pose in table_orbit().poses(4, 30.0, 0.0).unwrap() {
        let v = s.render(&k, &pose.pose);
        for (i, &z) in v.depth.data.iter().enumerate() {
            if z > 0.0 {
                let p = pose.pose.apply(k.unproject((i % 64) as f64, (i / 64) as f64, z as f64));
                let d = bvh.nearest(p).unwrap().distance;
                assert!(d <= gt.error_bound + 2e-6, "surface point {p:?} is {d} from the mesh");
            }
        }
    }
    // every triangle faces out: its normal agrees with its vertex normals and a point just
    // in front of it is outside every solid, but near where solids touch (the table-top
    // slivers between a round footprint's polygon and its circle lie under the cylinder;
    // the facets of a sphere around its point of contact with what it rests on)
    let mut under = 0;
    for t in &m.triangles {
        let [a, b, c] = t.map(|i| m.positions[i as usize].map(|v| v as f64));
        let n = drnet_wgpu::fusion::geom::cross(sub(b, a), sub(c, a));
        let cen = scale(add(add(a, b), c), 1.0 / 3.0);
        for &i in t {
            assert!(dot(n, m.normals[i as usize].map(|v| v as f64)) > 0.0, "{t:?} {a:?} {b:?} {c:?} area {}", norm(n));
        }
        let front = add(cen, scale(n, 1e-4 / norm(n)));
        if s.signed_distance(front) <= 0.0 {
            let contact = [0.0, 0.12].iter().any(|z| (cen[2] - TABLE_ORIGIN[2] - z).abs() < 1e-3);
            assert!(contact, "triangle {t:?} at {cen:?} faces into a solid");
            under += 1;
        }
    }
    assert!(under < m.triangle_count() / 100, "{under}");
    // the area is the analytic one: table top less three footprints, its sides, the visible
    // faces of the box and cube, the cylinder's side and top, the two spheres
    let (r, rs, rb) = (0.05, 0.07, 0.035);
    let area = (1.0 * 0.8 - 0.24 * 0.14 - 0.09 * 0.09 - PI * r * r)
        + 2.0 * (1.0 + 0.8) * 0.04
        + (0.24 * 0.14 + 2.0 * (0.24 + 0.14) * 0.12)
        + 5.0 * 0.09 * 0.09
        + (2.0 * PI * r * 0.2 + PI * r * r)
        + 4.0 * PI * (rs * rs + rb * rb);
    let got = surface_area(m);
    assert!((got - area).abs() < 1e-3 * area, "area {got} vs {area}");
}

#[test]
fn closest_point_agrees_with_the_mesh_everywhere_near_the_scene() {
    // random points around the objects: the analytic distance and the mesh distance differ
    // by at most the mesh's bound, the closest point is on the surface, and the sign says
    // whether the point is inside a solid
    let s = table_scene();
    let gt = s.ground_truth_mesh(1e-4, 0.1).unwrap();
    let bvh = TriangleBvh::from_mesh(&gt.mesh);
    let mut g = rng(19);
    for _ in 0..3000 {
        let p = add(TABLE_ORIGIN, [g.gen_range(-0.6..0.6), g.gen_range(-0.5..0.5), g.gen_range(-0.01..0.3)]);
        let c = s.closest_point(p);
        assert!((norm(sub(p, c.point)) - c.distance).abs() < 1e-12);
        assert!(s.closest_point(c.point).distance < 1e-12);
        let dm = bvh.nearest(p).unwrap().distance;
        assert!((dm - c.distance).abs() <= gt.error_bound + 1e-7, "{p:?}: mesh {dm} vs exact {}", c.distance);
        let inside = s.objects.iter().any(|o| o.solid.contains(p));
        assert_eq!(s.signed_distance(p) < 0.0, inside);
    }
}

#[test]
fn look_at_follows_the_camera_convention() {
    // from -y looking at the origin with z up: camera x = world x, y (down) = world -z
    let p = look_at([0.0, -1.0, 0.0], [0.0; 3], [0.0, 0.0, 1.0]).unwrap();
    assert_eq!(p.rotate([1.0, 0.0, 0.0]), [1.0, 0.0, 0.0]);
    assert_eq!(p.rotate([0.0, 1.0, 0.0]), [0.0, 0.0, -1.0]);
    assert_eq!(p.rotate([0.0, 0.0, 1.0]), [0.0, 1.0, 0.0]);
    assert!(look_at([0.0; 3], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]).is_err(), "looking along up");
}

#[test]
fn the_default_path_is_smooth_and_keeps_the_objects_in_view() {
    let s = table_scene();
    s.validate().unwrap();
    let orbit = table_orbit();
    let poses = orbit.poses(60, 30.0, 1000.0).unwrap();
    assert_eq!(poses[1].timestamp, 1000.033333);
    let k = default_intrinsics(80, 60);
    for (i, p) in poses.iter().enumerate() {
        p.pose.validate().unwrap();
        let dist = norm(sub(p.pose.t, orbit.target));
        assert!((0.6..=1.5).contains(&dist), "pose {i}: {dist} m from the target");
        if i > 0 {
            let step = norm(sub(p.pose.t, poses[i - 1].pose.t));
            assert!(step < 0.15, "pose {i}: a jump of {step} m");
        }
        // the target is near the image centre
        let c = p.pose.inverse().apply(orbit.target);
        let uv = k.project(c).unwrap();
        assert!((uv[0] - k.cx).abs() < 8.0 && (uv[1] - k.cy).abs() < 8.0, "pose {i}: target at {uv:?}");
        if i % 10 == 0 {
            let v = s.render(&k, &p.pose);
            let mut seen = [false; 6];
            for (o, z) in v.object.iter().zip(&v.depth.data) {
                if *o >= 0 {
                    seen[*o as usize] = true;
                    if *o > 0 {
                        assert!((0.4..=1.6).contains(z), "pose {i}: object {o} at {z} m");
                    }
                }
            }
            assert!(seen.iter().filter(|s| **s).count() >= 5, "pose {i}: {seen:?}");
        }
    }
}

#[test]
fn scenes_that_make_no_sense_are_refused() {
    let mut s = table_scene();
    s.objects[2].solid = Solid::Box { center: add(TABLE_ORIGIN, [-0.15, 0.08, 0.06]), yaw: 0.0, half: [0.05; 3] };
    assert!(s.validate().unwrap_err().to_string().contains("overlap"));
    let bad = one(Solid::Sphere { center: [0.0; 3], radius: -1.0 });
    assert!(bad.validate().is_err());
    let mut s = table_scene();
    s.support = Some(4);
    assert!(s.validate().unwrap_err().to_string().contains("not a box"));
}

#[test]
fn write_sequence_writes_a_tum_folder() {
    let d = TempDir::new("synth");
    let k = default_intrinsics(64, 48);
    let poses = table_orbit().poses(3, 30.0, 5.0).unwrap();
    let info = write_sequence(d.join("s"), &table_scene(), &k, &poses, 5000.0, 1e-4, |_, _| {}).unwrap();
    let mut names: Vec<String> = std::fs::read_dir(d.join("s")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["camera.txt", "depth", "depth.txt", "groundtruth.txt", "gt_mesh.ply", "rgb", "rgb.txt", "synthetic.json"]);
    assert_eq!(std::fs::read_dir(d.join("s/depth")).unwrap().count(), 3);
    assert!(info.gt_error_bound_m < 1e-4 && info.frames == 3 && info.valid_fraction > 0.3);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d.join("s/synthetic.json")).unwrap()).unwrap();
    assert_eq!(json["gt_triangles"].as_u64().unwrap() as usize, info.gt_triangles);
    let gt = drnet_wgpu::io::read_ply(d.join("s/gt_mesh.ply")).unwrap();
    assert_eq!(gt.triangle_count(), info.gt_triangles);
}
