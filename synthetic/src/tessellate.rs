//! The scene's ground-truth mesh ([`Scene::ground_truth_mesh`]): planar faces exactly (up to f32
//! rounding), spheres and cylinders finely, with a bound on the distance to the true surface.

use drnet_wgpu::error::{Error, Result};
use drnet_wgpu::fusion::geom::{add, cross, dot, normalize, scale, sub, V3};
use drnet_wgpu::io::Mesh;

use crate::scene::{rz, Hole, Patch, Scene, Texture};


/// The ground-truth mesh with its bound.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    pub mesh: Mesh,
    /// Every point of the mesh is within this distance (metres) of the true surface and
    /// every point of the true surface within it of the mesh.
    pub error_bound: f64,
}

impl Scene {
    /// Tessellates the scene surface: no point of a triangle farther than `tolerance`
    /// (metres) from the true surface, apart from f32 rounding (included in the returned
    /// bound). Planar faces are cut into cells of at most `max_cell` metres (for the
    /// per-vertex colours; the geometry is exact either way).
    pub fn ground_truth_mesh(&self, tolerance: f64, max_cell: f64) -> Result<GroundTruth> {
        self.validate()?;
        if !(tolerance > 0.0 && max_cell > 0.0) {
            return Err(Error::InvalidArgument(format!("tessellation tolerance {tolerance} and cell {max_cell} must be positive")));
        }
        let mut mb = MeshBuilder::default();
        let mut bound = 0.0f64;
        let segments = |r: f64| -> usize {
            // smallest N with r (1 - cos(pi / N)) <= tolerance
            let x = (1.0 - tolerance / r).clamp(-1.0, 1.0);
            ((std::f64::consts::PI / x.acos()).ceil() as usize).max(12)
        };
        for patch in self.patches() {
            let tex = self.objects[patch.object()].texture;
            match &patch {
                Patch::Rect { c, u, v, n, hu, hv, holes, .. } => {
                    let polys: Vec<Vec<[f64; 2]>> = holes
                        .iter()
                        .map(|h| match *h {
                            Hole::Rect { c, yaw, half } => [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
                                .iter()
                                .map(|s| {
                                    let q = rz(yaw, [s[0] * half[0], s[1] * half[1], 0.0]);
                                    [c[0] + q[0], c[1] + q[1]]
                                })
                                .collect(),
                            Hole::Disc { c: hc, r } => {
                                // the cylinder's own ring (same angles in world x, y)
                                let nseg = segments(r);
                                (0..nseg)
                                    .map(|j| {
                                        let t = 2.0 * std::f64::consts::PI * j as f64 / nseg as f64;
                                        let wp = [t.cos() * r, t.sin() * r, 0.0];
                                        [hc[0] + dot(wp, *u), hc[1] + dot(wp, *v)]
                                    })
                                    .collect()
                            }
                        })
                        .collect();
                    for h in holes {
                        if let Hole::Disc { r, .. } = h {
                            let nseg = segments(*r);
                            bound = bound.max(r * (1.0 - (std::f64::consts::PI / nseg as f64).cos()));
                        }
                    }
                    let (nu, nv) = (((2.0 * hu) / max_cell).ceil().max(1.0) as usize, ((2.0 * hv) / max_cell).ceil().max(1.0) as usize);
                    for iu in 0..nu {
                        for iv in 0..nv {
                            let a0 = -hu + 2.0 * hu * iu as f64 / nu as f64;
                            let a1 = -hu + 2.0 * hu * (iu + 1) as f64 / nu as f64;
                            let b0 = -hv + 2.0 * hv * iv as f64 / nv as f64;
                            let b1 = -hv + 2.0 * hv * (iv + 1) as f64 / nv as f64;
                            let mut pieces = vec![vec![[a0, b0], [a1, b0], [a1, b1], [a0, b1]]];
                            for hole in &polys {
                                pieces = pieces.iter().flat_map(|p| convex_difference(p, hole)).collect();
                            }
                            for piece in pieces {
                                let pts: Vec<V3> = piece.iter().map(|q| add(*c, add(scale(*u, q[0]), scale(*v, q[1])))).collect();
                                mb.fan(&pts, *n, &tex);
                            }
                        }
                    }
                }
                Patch::Disc { c, n, r, .. } => {
                    let nseg = segments(*r);
                    bound = bound.max(r * (1.0 - (std::f64::consts::PI / nseg as f64).cos()));
                    let mut ring: Vec<V3> = (0..nseg)
                        .map(|j| {
                            let t = 2.0 * std::f64::consts::PI * j as f64 / nseg as f64;
                            add(*c, [r * t.cos(), r * t.sin(), 0.0])
                        })
                        .collect();
                    if n[2] < 0.0 {
                        ring.reverse();
                    }
                    let ci = mb.vertex(*c, *n, &tex);
                    let first = mb.positions.len();
                    for p in &ring {
                        mb.vertex(*p, *n, &tex);
                    }
                    for j in 0..nseg {
                        mb.triangles.push([ci, (first + j) as u32, (first + (j + 1) % nseg) as u32]);
                    }
                }
                Patch::CylSide { c, r, hh, .. } => {
                    let nseg = segments(*r);
                    bound = bound.max(r * (1.0 - (std::f64::consts::PI / nseg as f64).cos()));
                    let first = mb.positions.len() as u32;
                    for j in 0..nseg {
                        let t = 2.0 * std::f64::consts::PI * j as f64 / nseg as f64;
                        let dir = [t.cos(), t.sin(), 0.0];
                        mb.vertex(add(*c, [r * dir[0], r * dir[1], -hh]), dir, &tex);
                        mb.vertex(add(*c, [r * dir[0], r * dir[1], *hh]), dir, &tex);
                    }
                    let n = nseg as u32;
                    for j in 0..n {
                        let (b0, t0) = (first + 2 * j, first + 2 * j + 1);
                        let (b1, t1) = (first + 2 * ((j + 1) % n), first + 2 * ((j + 1) % n) + 1);
                        mb.triangles.push([b0, b1, t1]);
                        mb.triangles.push([b0, t1, t0]);
                    }
                }
                Patch::Sphere { c, r, .. } => {
                    let mut n = ((0.64 / (2.0 * tolerance / r).sqrt()).ceil() as usize).max(1);
                    let tris = loop {
                        let tris = icosphere(n);
                        let err = tris.iter().map(|t| 1.0 - dot(normalize(cross(sub(t[1], t[0]), sub(t[2], t[0]))), t[0])).fold(0.0, f64::max) * r;
                        if err <= tolerance || n > 4096 {
                            bound = bound.max(err);
                            break tris;
                        }
                        n += 1;
                    };
                    for t in tris {
                        let i0 = mb.vertex(add(*c, scale(t[0], *r)), t[0], &tex);
                        let i1 = mb.vertex(add(*c, scale(t[1], *r)), t[1], &tex);
                        let i2 = mb.vertex(add(*c, scale(t[2], *r)), t[2], &tex);
                        mb.triangles.push([i0, i1, i2]);
                    }
                }
            }
        }
        let max_abs = mb.positions.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs() as f64));
        let rounding = 3f64.sqrt() * max_abs * f64::powi(2.0, -24);
        let mesh = Mesh { positions: mb.positions, normals: mb.normals, colors: mb.colors, triangles: mb.triangles };
        Ok(GroundTruth { mesh, error_bound: bound + rounding })
    }
}


/// Collects mesh vertices with normals and texture colours.
#[derive(Default)]
struct MeshBuilder {
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    colors: Vec<[u8; 3]>,
    triangles: Vec<[u32; 3]>,
}

impl MeshBuilder {
    fn vertex(&mut self, p: V3, n: V3, tex: &Texture) -> u32 {
        let c = tex.color(p);
        self.positions.push([p[0] as f32, p[1] as f32, p[2] as f32]);
        self.normals.push([n[0] as f32, n[1] as f32, n[2] as f32]);
        self.colors.push(c.map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8));
        (self.positions.len() - 1) as u32
    }

    /// A convex planar polygon (counter-clockwise seen from `n`) as a triangle fan, less
    /// the triangles that are degenerate once the vertices are stored as f32 (clipping can
    /// leave points a rounding error apart).
    fn fan(&mut self, pts: &[V3], n: V3, tex: &Texture) {
        if pts.len() < 3 {
            return;
        }
        let idx: Vec<u32> = pts.iter().map(|p| self.vertex(*p, n, tex)).collect();
        for j in 1..idx.len() - 1 {
            let t = [idx[0], idx[j], idx[j + 1]];
            let [a, b, c] = t.map(|i| self.positions[i as usize].map(|v| v as f64));
            if dot(cross(sub(b, a), sub(c, a)), n) > 1e-14 {
                self.triangles.push(t);
            }
        }
    }
}

fn area2(poly: &[[f64; 2]]) -> f64 {
    (0..poly.len()).map(|i| {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        a[0] * b[1] - a[1] * b[0]
    }).sum()
}

/// `poly` clipped to the left (`left`) or right of the directed line `a -> b`.
fn clip(poly: &[[f64; 2]], a: [f64; 2], b: [f64; 2], left: bool) -> Vec<[f64; 2]> {
    let side = |p: [f64; 2]| {
        let s = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        if left { s } else { -s }
    };
    let mut out = Vec::new();
    for i in 0..poly.len() {
        let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
        let (sp, sq) = (side(p), side(q));
        if sp >= 0.0 {
            out.push(p);
        }
        if (sp >= 0.0) != (sq >= 0.0) {
            let t = sp / (sp - sq);
            out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
        }
    }
    out
}

/// The convex polygon `poly` less the convex polygon `hole` (both counter-clockwise), as
/// disjoint convex pieces: the part outside the hole's first edge, then the part inside it
/// and outside the second, and so on.
fn convex_difference(poly: &[[f64; 2]], hole: &[[f64; 2]]) -> Vec<Vec<[f64; 2]>> {
    let bb = |p: &[[f64; 2]]| {
        p.iter().fold([f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY], |m, q| {
            [m[0].min(q[0]), m[1].min(q[1]), m[2].max(q[0]), m[3].max(q[1])]
        })
    };
    let (a, b) = (bb(poly), bb(hole));
    if a[2] <= b[0] || b[2] <= a[0] || a[3] <= b[1] || b[3] <= a[1] {
        return vec![poly.to_vec()];
    }
    let eps = 1e-14 * area2(poly).abs().max(1e-30);
    let mut out = Vec::new();
    let mut rest = poly.to_vec();
    for i in 0..hole.len() {
        let (p, q) = (hole[i], hole[(i + 1) % hole.len()]);
        let outside = clip(&rest, p, q, false);
        if outside.len() >= 3 && area2(&outside).abs() > eps {
            out.push(outside);
        }
        rest = clip(&rest, p, q, true);
        if rest.len() < 3 {
            break;
        }
    }
    out
}

/// The unit sphere as an icosahedron whose faces are cut into `n^2` triangles, projected
/// onto the sphere; counter-clockwise seen from outside.
fn icosphere(n: usize) -> Vec<[V3; 3]> {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let v: Vec<V3> = [
        [-1.0, t, 0.0], [1.0, t, 0.0], [-1.0, -t, 0.0], [1.0, -t, 0.0],
        [0.0, -1.0, t], [0.0, 1.0, t], [0.0, -1.0, -t], [0.0, 1.0, -t],
        [t, 0.0, -1.0], [t, 0.0, 1.0], [-t, 0.0, -1.0], [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| normalize(*p))
    .collect();
    const F: [[usize; 3]; 20] = [
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ];
    let mut out = Vec::with_capacity(20 * n * n);
    for f in F {
        let (a, b, c) = (v[f[0]], v[f[1]], v[f[2]]);
        let p = |i: usize, j: usize| {
            // i steps from a towards b, j from a towards c
            let (fi, fj) = (i as f64 / n as f64, j as f64 / n as f64);
            normalize(add(a, add(scale(sub(b, a), fi), scale(sub(c, a), fj))))
        };
        for i in 0..n {
            for j in 0..n - i {
                out.push([p(i, j), p(i + 1, j), p(i, j + 1)]);
                if i + j + 1 < n {
                    out.push([p(i + 1, j), p(i + 1, j + 1), p(i, j + 1)]);
                }
            }
        }
    }
    for tri in out.iter_mut() {
        let nrm = cross(sub(tri[1], tri[0]), sub(tri[2], tri[0]));
        if dot(nrm, tri[0]) < 0.0 {
            tri.swap(1, 2);
        }
    }
    out
}
