//! Fusion test helpers: cameras and parameters, f64 vector helpers, analytic scenes (planes,
//! spheres, boxes) with exact ray intersection, exact signed distance and a procedural colour,
//! their rendering to depth + colour, a camera arc, and block coordinates that collide in the
//! GPU volume's hash. Shared by the CPU reference's tests, the GPU volume's tests and the
//! fusion bench.
#![allow(dead_code)]

use std::collections::HashMap;

use drnet_wgpu::fusion::{Intrinsics, Pose, TsdfParams};

pub fn params(v: f32, mu: f32, budget: u32) -> TsdfParams {
    TsdfParams { voxel_size: v, truncation: mu, depth_min: 0.1, depth_max: 4.0, weight_cap: 100.0, block_budget: budget }
}

/// A camera whose optical axis passes through the centre of pixel `(w/2, h/2)`.
pub fn camera(w: u32, h: u32, f: f64) -> Intrinsics {
    Intrinsics { fx: f, fy: f, cx: (w / 2) as f64, cy: (h / 2) as f64, width: w, height: h }
}

pub fn translation(t: [f64; 3]) -> Pose {
    Pose { t, ..Pose::IDENTITY }
}

pub type V3 = [f64; 3];

pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
pub fn unit(a: V3) -> V3 {
    scale(a, 1.0 / norm(a))
}
pub fn f64s(p: [f32; 3]) -> V3 {
    p.map(|x| x as f64)
}

/// Camera-to-world pose of a camera at `eye` looking at `target`, image y along world +y as
/// far as possible (OpenCV axes: x right, y down, z forward).
pub fn look_at(eye: V3, target: V3) -> Pose {
    let z = unit(sub(target, eye));
    let x = unit(cross(z, [0.0, -1.0, 0.0]));
    let y = cross(z, x);
    Pose { r: [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]], t: eye }
}

/// Analytic primitives with exact ray intersection and exact signed distance.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// Points with `n . p = c`, `n` unit, towards free space.
    Plane { n: V3, c: f64 },
    Sphere { c: V3, r: f64 },
    /// Axis-aligned box.
    Box { lo: V3, hi: V3 },
}

impl Shape {
    /// The smallest `s > 0` with `o + s d` on the surface (seen from outside), and the unit
    /// outward normal there.
    pub fn intersect(&self, o: V3, d: V3) -> Option<(f64, V3)> {
        match *self {
            Shape::Plane { n, c } => {
                let nd = dot(n, d);
                let s = (c - dot(n, o)) / nd;
                (nd < 0.0 && s > 0.0).then_some((s, n))
            }
            Shape::Sphere { c, r } => {
                let oc = sub(o, c);
                let (a, b, cc) = (dot(d, d), dot(oc, d), dot(oc, oc) - r * r);
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let s = (-b - disc.sqrt()) / a;
                (s > 0.0).then(|| (s, unit(sub(add(o, scale(d, s)), c))))
            }
            Shape::Box { lo, hi } => {
                let (mut t0, mut t1, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0);
                for a in 0..3 {
                    let (ta, tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
                    let (ta, tb) = (ta.min(tb), ta.max(tb));
                    if ta > t0 {
                        t0 = ta;
                        axis = a;
                    }
                    t1 = t1.min(tb);
                }
                if t0 > t1 || t0 <= 0.0 {
                    return None;
                }
                let mut n = [0.0; 3];
                n[axis] = if d[axis] > 0.0 { -1.0 } else { 1.0 };
                Some((t0, n))
            }
        }
    }

    pub fn sdf(&self, p: V3) -> f64 {
        match *self {
            Shape::Plane { n, c } => dot(n, p) - c,
            Shape::Sphere { c, r } => norm(sub(p, c)) - r,
            Shape::Box { lo, hi } => {
                let q = [0, 1, 2].map(|a| (p[a] - 0.5 * (lo[a] + hi[a])).abs() - 0.5 * (hi[a] - lo[a]));
                norm(q.map(|x| x.max(0.0))) + q[0].max(q[1]).max(q[2]).min(0.0)
            }
        }
    }
}

/// A procedural colour in world coordinates (view-independent), RGB in [0, 1].
pub fn albedo(p: V3) -> [f32; 3] {
    let s = |x: f64| (0.5 + 0.4 * (x * 23.0).sin()) as f32;
    [s(p[0]), s(p[1] + 0.3), s(p[2] + 0.7)]
}

/// Depth (camera z), colour and the cosine between the surface normal and the viewing ray, per
/// pixel centre (depth 0 where nothing is hit).
pub struct Render {
    pub depth: Vec<f32>,
    pub color: Vec<[f32; 3]>,
    pub cos: Vec<f64>,
}

pub fn render(scene: &[Shape], k: &Intrinsics, pose: &Pose) -> Render {
    let n = (k.width * k.height) as usize;
    let mut out = Render { depth: vec![0.0; n], color: vec![[0.0; 3]; n], cos: vec![0.0; n] };
    for row in 0..k.height {
        for col in 0..k.width {
            let r = [(col as f64 - k.cx) / k.fx, (row as f64 - k.cy) / k.fy, 1.0];
            let d = pose.rotate(r);
            let hit = scene
                .iter()
                .filter_map(|s| s.intersect(pose.t, d))
                .min_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
            if let Some((s, nrm)) = hit {
                let i = (row * k.width + col) as usize;
                out.depth[i] = s as f32; // camera z = s because r.z = 1
                out.color[i] = albedo(add(pose.t, scale(d, s)));
                out.cos[i] = -dot(nrm, d) / norm(d);
            }
        }
    }
    out
}

pub fn scene_sdf(scene: &[Shape], p: V3) -> f64 {
    scene.iter().map(|s| s.sdf(p)).fold(f64::INFINITY, f64::min)
}

/// A wall, a sphere and a box, pairwise at least 0.1 m apart, so the scene's signed distance
/// `min_i sdf_i` is exact on both sides of every surface.
pub fn analytic_scene() -> Vec<Shape> {
    vec![
        Shape::Plane { n: [0.0, 0.0, -1.0], c: -1.5 },
        Shape::Sphere { c: [-0.2, 0.05, 1.0], r: 0.2 },
        Shape::Box { lo: [0.1, -0.15, 0.85], hi: [0.4, 0.25, 1.2] },
    ]
}

/// Five views on an arc (-30 .. 30 degrees) one metre from the scene's centre, a little above it.
pub fn arc_poses() -> Vec<Pose> {
    let target = [0.0, 0.05, 1.05];
    (0..5)
        .map(|i| {
            let a = (-30.0 + 15.0 * i as f64).to_radians();
            look_at(add(target, [a.sin(), -0.25, -a.cos()]), target)
        })
        .collect()
}

/// The ray of pixel (col, row) of a camera at the origin looking along +z.
pub fn pixel_ray(k: &Intrinsics, col: usize, row: usize) -> V3 {
    [(col as f64 - k.cx) / k.fx, (row as f64 - k.cy) / k.fy, 1.0]
}

/// The GPU volume's block hash (`fusion::volume::hash_slot`): `(x * 73856093 ^ y * 19349669 ^ z * 83492791) mod
/// capacity` on wrapping u32 products.
pub fn gpu_hash(k: [i32; 3], capacity: u32) -> u32 {
    ((k[0] as u32).wrapping_mul(73_856_093) ^ (k[1] as u32).wrapping_mul(19_349_669) ^ (k[2] as u32).wrapping_mul(83_492_791))
        % capacity
}


/// Block coordinates in [-24, 24)^3 grouped by the bucket [`gpu_hash`] puts them in for a table
/// of `capacity` slots, the buckets of at least 40 blocks only, sorted by bucket.
pub fn colliding_buckets(capacity: u32) -> Vec<(u32, Vec<[i32; 3]>)> {
    let mut buckets: HashMap<u32, Vec<[i32; 3]>> = HashMap::new();
    for x in -24..24 {
        for y in -24..24 {
            for z in -24..24 {
                buckets.entry(gpu_hash([x, y, z], capacity)).or_default().push([x, y, z]);
            }
        }
    }
    let mut full: Vec<_> = buckets.into_iter().filter(|(_, v)| v.len() >= 40).collect();
    full.sort_by_key(|(h, _)| *h);
    full
}

/// The distances of a fused mesh's vertices to `scene`, sorted, after checking that every vertex
/// is within `bound` of it and that each primitive got at least 2000 vertices within half a
/// voxel `v` (so no part of the scene is missing).
pub fn check_mesh_on_scene(mesh: &drnet_wgpu::fusion::Mesh, scene: &[Shape], bound: f64, v: f32) -> Vec<f64> {
    let mut errs: Vec<f64> = mesh.positions.iter().map(|p| scene_sdf(scene, f64s(*p)).abs()).collect();
    for (p, e) in mesh.positions.iter().zip(&errs) {
        assert!(*e <= bound, "vertex {p:?} is {e} m off the scene (bound {bound})");
    }
    for (i, shape) in scene.iter().enumerate() {
        let near = mesh.positions.iter().filter(|p| shape.sdf(f64s(**p)).abs() < 0.5 * v as f64).count();
        assert!(near > 2000, "primitive {i} has {near} vertices on it");
    }
    errs.sort_by(|a, b| a.partial_cmp(b).unwrap());
    errs
}
