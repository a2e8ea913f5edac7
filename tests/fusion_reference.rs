//! The CPU reference of the TSDF volume (`fusion::reference`) against hand-derived answers:
//! allocation and the block budget, integration, raycasting, marching cubes, end to end on an
//! analytic scene. Every tolerance is derived in the comment above its check.
//! `cargo test --release --test fusion_reference`.

use std::collections::{HashMap, HashSet};

use drnet_wgpu::fusion::reference::mc_tables::{case_index, tri_table, CORNERS, EDGES};
use drnet_wgpu::fusion::reference::{
    self as fref, allocate, integrate, marching_cubes, raycast, DepthFrame, MeshParams, PreviewMode, Volume, Voxel,
};
use drnet_wgpu::fusion::{block_of, Intrinsics, Mesh, Pose, TsdfParams, BLOCK};
use rand::{rngs::SmallRng, Rng, SeedableRng};

// ------------------------------------------------------------------------------ helpers

fn params(v: f32, mu: f32, budget: u32) -> TsdfParams {
    TsdfParams { voxel_size: v, truncation: mu, depth_min: 0.1, depth_max: 4.0, weight_cap: 100.0, block_budget: budget }
}

/// A camera whose optical axis passes through the centre of pixel `(w/2, h/2)`.
fn camera(w: u32, h: u32, f: f64) -> Intrinsics {
    Intrinsics { fx: f, fy: f, cx: (w / 2) as f64, cy: (h / 2) as f64, width: w, height: h }
}

fn translation(t: [f64; 3]) -> Pose {
    Pose { t, ..Pose::IDENTITY }
}

type V3 = [f64; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
fn unit(a: V3) -> V3 {
    scale(a, 1.0 / norm(a))
}
fn f64s(p: [f32; 3]) -> V3 {
    p.map(|x| x as f64)
}

/// Camera-to-world pose of a camera at `eye` looking at `target`, image y along world +y as
/// far as possible (OpenCV axes: x right, y down, z forward).
fn look_at(eye: V3, target: V3) -> Pose {
    let z = unit(sub(target, eye));
    let x = unit(cross(z, [0.0, -1.0, 0.0]));
    let y = cross(z, x);
    Pose { r: [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]], t: eye }
}

/// Analytic primitives with exact ray intersection and exact signed distance.
#[derive(Clone, Copy, Debug)]
enum Shape {
    /// Points with `n . p = c`, `n` unit, towards free space.
    Plane { n: V3, c: f64 },
    Sphere { c: V3, r: f64 },
    /// Axis-aligned box.
    Box { lo: V3, hi: V3 },
}

impl Shape {
    /// The smallest `s > 0` with `o + s d` on the surface (seen from outside), and the unit
    /// outward normal there.
    fn intersect(&self, o: V3, d: V3) -> Option<(f64, V3)> {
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

    fn sdf(&self, p: V3) -> f64 {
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
fn albedo(p: V3) -> [f32; 3] {
    let s = |x: f64| (0.5 + 0.4 * (x * 23.0).sin()) as f32;
    [s(p[0]), s(p[1] + 0.3), s(p[2] + 0.7)]
}

/// Depth (camera z), colour and the cosine between the surface normal and the viewing ray, per
/// pixel centre (depth 0 where nothing is hit).
struct Render {
    depth: Vec<f32>,
    color: Vec<[f32; 3]>,
    cos: Vec<f64>,
}

fn render(scene: &[Shape], k: &Intrinsics, pose: &Pose) -> Render {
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

fn scene_sdf(scene: &[Shape], p: V3) -> f64 {
    scene.iter().map(|s| s.sdf(p)).fold(f64::INFINITY, f64::min)
}

/// Every undirected edge used by exactly two triangles and every directed edge by exactly
/// one (a closed, consistently wound surface); returns the number of edges.
fn check_closed(mesh: &Mesh) -> usize {
    let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
    for t in &mesh.triangles {
        assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2], "degenerate triangle {t:?}");
        for j in 0..3 {
            *directed.entry((t[j], t[(j + 1) % 3])).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &directed {
        assert_eq!(n, 1, "directed edge {a}->{b} used {n} times");
        assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}->{b} has no opposite (boundary or flipped triangle)");
    }
    directed.len() / 2
}

fn check_no_duplicate_vertices(mesh: &Mesh) {
    let mut seen = HashSet::new();
    for p in &mesh.positions {
        assert!(seen.insert(p.map(f32::to_bits)), "duplicate vertex {p:?}");
    }
    let used: HashSet<u32> = mesh.triangles.iter().flatten().copied().collect();
    assert_eq!(used.len(), mesh.positions.len(), "a vertex no triangle uses");
}

/// `(1/6) sum a . (b x c)`: the enclosed volume of a closed mesh wound outwards.
fn signed_volume(mesh: &Mesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| f64s(mesh.positions[i as usize]));
            dot(a, cross(b, c)) / 6.0
        })
        .sum()
}

/// The winding number of a closed mesh around `p` (solid angles, van Oosterom & Strackee).
fn winding_number(mesh: &Mesh, p: V3) -> f64 {
    let mut total = 0.0;
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| sub(f64s(mesh.positions[i as usize]), p));
        let (la, lb, lc) = (norm(a), norm(b), norm(c));
        let num = dot(a, cross(b, c));
        let den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
        total += 2.0 * num.atan2(den);
    }
    total / (4.0 * std::f64::consts::PI)
}

// ------------------------------------------------------------------ marching-cubes table

#[test]
fn mc_table_uses_exactly_the_crossed_edges_of_every_case() {
    let table = tri_table();
    for (case, row) in table.iter().enumerate() {
        let inside = |c: usize| case >> c & 1 == 1;
        let crossed: HashSet<usize> = (0..12).filter(|&e| inside(EDGES[e][0]) != inside(EDGES[e][1])).collect();
        let n = row.iter().position(|&e| e < 0).unwrap_or(16);
        assert!(n % 3 == 0 && n <= 15, "case {case}: {n} entries");
        assert!(row[n..].iter().all(|&e| e == -1), "case {case}: entries after the terminator");
        let used: HashSet<usize> = row[..n].iter().map(|&e| e as usize).collect();
        assert_eq!(used, crossed, "case {case}");
        for t in row[..n].chunks(3) {
            assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2], "case {case}: degenerate {t:?}");
        }
    }
    // a case and its complement cross the same edges; cases 0 and 255 have no triangles
    assert_eq!(table[0][0], -1);
    assert_eq!(table[255][0], -1);
    // the corner numbering of Lorensen & Cline / Bourke
    assert_eq!(CORNERS[6], [1, 1, 1]);
    assert_eq!(case_index(&[-1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, -0.5]), 0b1000_0001);
}

/// A random field of signs on a 16^3 grid (two blocks a side, so block borders are crossed)
/// whose outer layer is positive: its marching-cubes mesh must be closed and wound
/// consistently, every case must occur (so the whole table is exercised), and the winding
/// number of the mesh around each grid voxel must be exactly 1 for negative voxels and 0 for
/// positive ones (the surface separates them and faces point to positive values). Winding
/// numbers are sums of solid angles in f64 with the point at least 0.05 voxel away from the
/// surface; they are integers to 1e-6.
#[test]
fn mc_random_field_is_closed_and_encloses_exactly_the_negative_voxels() {
    let v = 0.01;
    let mut vol = Volume::new(params(v, 0.04, 1000)).unwrap();
    vol.allocate_region([0.0; 3], [0.15; 3]);
    assert_eq!(vol.block_count(), 8);
    let mut rng = SmallRng::seed_from_u64(19);
    let mut values = HashMap::new();
    for z in 0..16 {
        for y in 0..16 {
            for x in 0..16 {
                let border = [x, y, z].iter().any(|&c| c == 0 || c == 15);
                // magnitudes in [0.1, 1]: no vertex within 0.05 voxel of a grid point
                let f: f32 = if border { 1.0 } else { rng.gen_range(0.1f32..1.0) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 } };
                values.insert([x, y, z], f);
                assert!(vol.set_voxel([x, y, z], Voxel { tsdf: f, weight: 1.0, color: [0.5; 3] }));
            }
        }
    }
    let mesh = marching_cubes(&vol, &MeshParams::default());
    assert!(mesh.triangle_count() > 1000);
    check_closed(&mesh);
    check_no_duplicate_vertices(&mesh);
    let mut cases = HashSet::new();
    for z in 0..15 {
        for y in 0..15 {
            for x in 0..15 {
                let f = CORNERS.map(|c| values[&[x + c[0], y + c[1], z + c[2]]]);
                cases.insert(case_index(&f));
            }
        }
    }
    assert_eq!(cases.len(), 256, "the seeded field should contain every case");
    for (g, &f) in &values {
        let w = winding_number(&mesh, g.map(|c| c as f64 * v as f64));
        let want = if f < 0.0 { 1.0 } else { 0.0 };
        assert!((w - want).abs() < 1e-6, "voxel {g:?} (F {f}): winding number {w}, want {want}");
    }
}
