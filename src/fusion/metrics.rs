//! Mesh metrics: a reconstruction scored against a ground-truth mesh. All in metres.
//!
//! * **Point-to-plane RMSE** (StereoDRNet's figure): for every vertex of the reconstruction,
//!   the distance to the plane of the nearest ground-truth triangle (along that triangle's
//!   normal, through the nearest point); the root mean square over all vertices, no cut-off.
//! * **Accuracy**: mean distance from points sampled on the reconstruction to the GT
//!   surface; **completeness**: mean distance from points sampled on the GT to the
//!   reconstruction.
//! * **Precision / recall / F-score at tau** (Tanks and Temples): the share of
//!   reconstruction samples within tau of the GT, of GT samples within tau of the
//!   reconstruction, and their harmonic mean.
//!
//! Samples are drawn uniformly by area (seeded, so the figures repeat exactly) at
//! `samples_per_tau2 / tau^2` per square metre (default 4: a mean spacing of about tau / 2),
//! at most `max_samples` per mesh. A reconstruction without faces is scored as a point
//! cloud: its vertices are the samples and distances to it are distances to the nearest
//! vertex. Distances are exact point-triangle distances found through a bounding volume
//! hierarchy ([`TriangleBvh`]).

use super::geom::{closest_point_triangle, cross, dist2, dot, norm, scale, sub, to_f64, SplitMix64, V3};
use super::camera::{Intrinsics, Pose};
use super::icp::IcpParams;
use super::normals::{bilateral, vertex_normal};
use crate::io::Mesh;
use crate::error::{Error, Result};
use serde::Serialize;
use std::path::Path;

/// How the metrics are computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricOptions {
    /// Distance threshold of precision / recall / F-score, metres.
    pub tau: f64,
    /// Samples per `tau^2` of surface.
    pub samples_per_tau2: f64,
    /// Most samples drawn on one mesh.
    pub max_samples: usize,
    pub seed: u64,
    /// Threads for the distance queries (0: as many as the machine has).
    pub threads: usize,
}

impl Default for MetricOptions {
    fn default() -> Self {
        MetricOptions { tau: 0.005, samples_per_tau2: 4.0, max_samples: 2_000_000, seed: 1, threads: 0 }
    }
}

/// The figures (see the module doc).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MeshMetrics {
    pub tau_m: f64,
    pub point_to_plane_rmse_m: f64,
    pub accuracy_m: f64,
    pub completeness_m: f64,
    pub precision: f64,
    pub recall: f64,
    pub f_score: f64,
    pub recon_vertices: usize,
    pub recon_triangles: usize,
    pub gt_triangles: usize,
    pub recon_samples: usize,
    pub gt_samples: usize,
    pub samples_per_m2: f64,
    pub seed: u64,
}

impl std::fmt::Display for MeshMetrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mm = |v: f64| v * 1000.0;
        let t = mm(self.tau_m);
        writeln!(
            f,
            "point-to-plane RMSE  {:8.3} mm   (all {} reconstruction vertices to the nearest GT triangle's plane, no cut-off)",
            mm(self.point_to_plane_rmse_m),
            self.recon_vertices
        )?;
        writeln!(f, "accuracy             {:8.3} mm   (mean distance, {} reconstruction samples -> GT)", mm(self.accuracy_m), self.recon_samples)?;
        writeln!(f, "completeness         {:8.3} mm   (mean distance, {} GT samples -> reconstruction)", mm(self.completeness_m), self.gt_samples)?;
        writeln!(f, "precision @ {t:.2} mm  {:7.2} %    (reconstruction samples within tau of the GT)", 100.0 * self.precision)?;
        writeln!(f, "recall    @ {t:.2} mm  {:7.2} %    (GT samples within tau of the reconstruction)", 100.0 * self.recall)?;
        write!(f, "F-score   @ {t:.2} mm  {:7.2} %    ({:.0} samples per m^2, seed {})", 100.0 * self.f_score, self.samples_per_m2, self.seed)
    }
}

// ------------------------------------------------------------------------------------ BVH

#[derive(Clone, Copy, Debug)]
struct Node {
    min: V3,
    max: V3,
    /// Leaf: first triangle; inner node: index of the left child (the right one follows it).
    start: u32,
    /// Triangles in a leaf, 0 for an inner node.
    count: u32,
}

/// The nearest point of a triangle set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    pub point: V3,
    pub distance: f64,
    /// Index of the triangle in the order given.
    pub triangle: u32,
}

/// A bounding volume hierarchy over triangles (median split on the longest axis, up to 4
/// triangles per leaf) answering exact nearest-point queries.
#[derive(Clone, Debug)]
pub struct TriangleBvh {
    tris: Vec<[V3; 3]>,
    ids: Vec<u32>,
    nodes: Vec<Node>,
}

fn bounds(tris: &[[V3; 3]]) -> (V3, V3) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for t in tris {
        for p in t {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    (lo, hi)
}

fn box_dist2(p: V3, lo: V3, hi: V3) -> f64 {
    let mut d = 0.0;
    for k in 0..3 {
        let v = (lo[k] - p[k]).max(p[k] - hi[k]).max(0.0);
        d += v * v;
    }
    d
}

impl TriangleBvh {
    /// Over the triangles of `mesh`; a mesh without triangles gives one (degenerate)
    /// triangle per vertex, so queries find the nearest vertex.
    pub fn from_mesh(mesh: &Mesh) -> TriangleBvh {
        let p: Vec<V3> = mesh.positions.iter().map(|q| to_f64(*q)).collect();
        if mesh.triangles.is_empty() {
            return TriangleBvh::new(p.iter().map(|q| [*q, *q, *q]).collect());
        }
        TriangleBvh::new(mesh.triangles.iter().map(|t| [p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]]).collect())
    }

    pub fn new(tris: Vec<[V3; 3]>) -> TriangleBvh {
        const LEAF: usize = 4;
        let n = tris.len();
        let centroid: Vec<V3> = tris.iter().map(|t| scale([t[0][0] + t[1][0] + t[2][0], t[0][1] + t[1][1] + t[2][1], t[0][2] + t[1][2] + t[2][2]], 1.0 / 3.0)).collect();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut nodes = vec![Node { min: [0.0; 3], max: [0.0; 3], start: 0, count: 0 }];
        // (node, range start, range end)
        let mut stack = vec![(0usize, 0usize, n)];
        while let Some((ni, s, e)) = stack.pop() {
            let range: Vec<[V3; 3]> = order[s..e].iter().map(|&i| tris[i as usize]).collect();
            let (lo, hi) = bounds(&range);
            nodes[ni].min = lo;
            nodes[ni].max = hi;
            if e - s <= LEAF {
                nodes[ni].start = s as u32;
                nodes[ni].count = (e - s) as u32;
                continue;
            }
            let mut clo = [f64::INFINITY; 3];
            let mut chi = [f64::NEG_INFINITY; 3];
            for &i in &order[s..e] {
                for k in 0..3 {
                    clo[k] = clo[k].min(centroid[i as usize][k]);
                    chi[k] = chi[k].max(centroid[i as usize][k]);
                }
            }
            let axis = (0..3).fold(0, |b, k| if chi[k] - clo[k] > chi[b] - clo[b] { k } else { b });
            let mid = (e - s) / 2;
            order[s..e].select_nth_unstable_by(mid, |&a, &b| centroid[a as usize][axis].total_cmp(&centroid[b as usize][axis]).then(a.cmp(&b)));
            let left = nodes.len();
            nodes.push(Node { min: [0.0; 3], max: [0.0; 3], start: 0, count: 0 });
            nodes.push(Node { min: [0.0; 3], max: [0.0; 3], start: 0, count: 0 });
            nodes[ni].start = left as u32;
            nodes[ni].count = 0;
            stack.push((left, s, s + mid));
            stack.push((left + 1, s + mid, e));
        }
        let sorted = order.iter().map(|&i| tris[i as usize]).collect();
        TriangleBvh { tris: sorted, ids: order, nodes }
    }

    pub fn len(&self) -> usize {
        self.tris.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// The nearest point of the triangles to `p` (`None` when there are none). Of triangles
    /// at the same distance, the one given first wins, so the answer does not depend on the
    /// tree's shape.
    pub fn nearest(&self, p: V3) -> Option<Nearest> {
        if self.tris.is_empty() {
            return None;
        }
        let mut best_d2 = f64::INFINITY;
        let mut best = (p, u32::MAX);
        let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
        stack.push((0, box_dist2(p, self.nodes[0].min, self.nodes[0].max)));
        while let Some((ni, d2)) = stack.pop() {
            if d2 > best_d2 {
                continue;
            }
            let node = self.nodes[ni as usize];
            if node.count > 0 {
                for i in node.start..node.start + node.count {
                    let t = &self.tris[i as usize];
                    let q = closest_point_triangle(p, t[0], t[1], t[2]);
                    let d = dist2(p, q);
                    let id = self.ids[i as usize];
                    if d < best_d2 || (d == best_d2 && id < best.1) {
                        best_d2 = d;
                        best = (q, id);
                    }
                }
                continue;
            }
            let (l, r) = (node.start, node.start + 1);
            let dl = box_dist2(p, self.nodes[l as usize].min, self.nodes[l as usize].max);
            let dr = box_dist2(p, self.nodes[r as usize].min, self.nodes[r as usize].max);
            // the nearer child is popped first
            if dl <= dr {
                stack.push((r, dr));
                stack.push((l, dl));
            } else {
                stack.push((l, dl));
                stack.push((r, dr));
            }
        }
        Some(Nearest { point: best.0, distance: best_d2.sqrt(), triangle: best.1 })
    }
}

// ------------------------------------------------------------------------------- sampling

/// Total area of a mesh's triangles (m^2).
pub fn surface_area(mesh: &Mesh) -> f64 {
    triangle_areas(mesh).iter().sum()
}

fn triangle_areas(mesh: &Mesh) -> Vec<f64> {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| to_f64(mesh.positions[i as usize]));
            0.5 * norm(cross(sub(b, a), sub(c, a)))
        })
        .collect()
}

/// `n` points uniformly distributed by area on the mesh's triangles, from `seed`.
pub fn sample_surface(mesh: &Mesh, n: usize, seed: u64) -> Vec<V3> {
    let areas = triangle_areas(mesh);
    let mut cum = Vec::with_capacity(areas.len());
    let mut total = 0.0;
    for a in &areas {
        total += a;
        cum.push(total);
    }
    if total <= 0.0 || n == 0 {
        return Vec::new();
    }
    let mut rng = SplitMix64(seed);
    (0..n)
        .map(|_| {
            let x = rng.next_f64() * total;
            let i = cum.partition_point(|&c| c <= x).min(cum.len() - 1);
            let [a, b, c] = mesh.triangles[i].map(|k| to_f64(mesh.positions[k as usize]));
            let s = rng.next_f64().sqrt();
            let r2 = rng.next_f64();
            let (u, v, w) = (1.0 - s, s * (1.0 - r2), s * r2);
            [0, 1, 2].map(|k| u * a[k] + v * b[k] + w * c[k])
        })
        .collect()
}

/// `f` over `items` on `threads` threads (0: all), results in order.
fn par_map<T: Sync, R: Send + Default + Clone>(items: &[T], threads: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = if threads == 0 { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) } else { threads };
    let chunk = items.len().div_ceil(threads.max(1)).max(1);
    let mut out = vec![R::default(); items.len()];
    std::thread::scope(|s| {
        for (src, dst) in items.chunks(chunk).zip(out.chunks_mut(chunk)) {
            let f = &f;
            s.spawn(move || {
                for (a, b) in src.iter().zip(dst.iter_mut()) {
                    *b = f(a);
                }
            });
        }
    });
    out
}

// -------------------------------------------------------------------------------- metrics

/// Scores `recon` against `gt` (see the module doc).
pub fn evaluate_meshes(recon: &Mesh, gt: &Mesh, opts: &MetricOptions) -> Result<MeshMetrics> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !positive(opts.tau) || !positive(opts.samples_per_tau2) || opts.max_samples == 0 {
        return Err(Error::InvalidArgument(format!(
            "metric options {opts:?}: need tau > 0, samples per tau^2 > 0 and max samples > 0"
        )));
    }
    if gt.triangles.is_empty() || surface_area(gt) <= 0.0 {
        return Err(Error::InvalidArgument("the ground-truth mesh has no triangles (or no area): it must be a surface".into()));
    }
    if recon.positions.is_empty() {
        return Err(Error::InvalidArgument("the reconstruction has no vertices".into()));
    }
    for (what, m) in [("reconstruction", recon), ("ground-truth mesh", gt)] {
        if let Some(i) = m.positions.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::InvalidArgument(format!("{what}: vertex {i} is not finite")));
        }
        if let Some(i) = m.triangles.iter().position(|t| t.iter().any(|&v| v as usize >= m.positions.len())) {
            return Err(Error::InvalidArgument(format!("{what}: triangle {i} names a missing vertex")));
        }
    }
    let density = opts.samples_per_tau2 / (opts.tau * opts.tau);
    let count = |m: &Mesh| ((surface_area(m) * density).ceil() as usize).clamp(1, opts.max_samples);
    let gt_bvh = TriangleBvh::from_mesh(gt);
    let recon_bvh = TriangleBvh::from_mesh(recon);
    let gt_tris: Vec<[V3; 3]> = gt.triangles.iter().map(|t| t.map(|i| to_f64(gt.positions[i as usize]))).collect();

    // point-to-plane over the reconstruction's vertices
    let verts: Vec<V3> = recon.positions.iter().map(|p| to_f64(*p)).collect();
    let p2p = par_map(&verts, opts.threads, |p| {
        let Some(nr) = gt_bvh.nearest(*p) else { return 0.0 };
        let t = gt_tris[nr.triangle as usize];
        let n = cross(sub(t[1], t[0]), sub(t[2], t[0]));
        let l = norm(n);
        if l > 0.0 {
            dot(sub(*p, t[0]), n).abs() / l
        } else {
            nr.distance
        }
    });
    let rmse = (p2p.iter().map(|d| d * d).sum::<f64>() / p2p.len() as f64).sqrt();

    let recon_samples = if recon.triangles.is_empty() {
        if verts.len() <= opts.max_samples {
            verts.clone()
        } else {
            // a seeded subset of the vertices
            let mut rng = SplitMix64(opts.seed ^ 0x5EED);
            (0..opts.max_samples).map(|_| verts[(rng.next_u64() % verts.len() as u64) as usize]).collect()
        }
    } else {
        sample_surface(recon, count(recon), opts.seed)
    };
    let gt_samples = sample_surface(gt, count(gt), opts.seed.wrapping_add(0x9E37_79B9));
    let acc = par_map(&recon_samples, opts.threads, |p| gt_bvh.nearest(*p).map_or(f64::INFINITY, |n| n.distance));
    let comp = par_map(&gt_samples, opts.threads, |p| recon_bvh.nearest(*p).map_or(f64::INFINITY, |n| n.distance));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let within = |v: &[f64]| v.iter().filter(|d| **d < opts.tau).count() as f64 / v.len().max(1) as f64;
    let (precision, recall) = (within(&acc), within(&comp));
    let f_score = if precision + recall > 0.0 { 2.0 * precision * recall / (precision + recall) } else { 0.0 };
    Ok(MeshMetrics {
        tau_m: opts.tau,
        point_to_plane_rmse_m: rmse,
        accuracy_m: mean(&acc),
        completeness_m: mean(&comp),
        precision,
        recall,
        f_score,
        recon_vertices: recon.positions.len(),
        recon_triangles: recon.triangles.len(),
        gt_triangles: gt.triangles.len(),
        recon_samples: recon_samples.len(),
        gt_samples: gt_samples.len(),
        samples_per_m2: density,
        seed: opts.seed,
    })
}

/// Reads two PLY files (see [`crate::io::ply`]) and scores the first against the second.
pub fn evaluate(recon_path: impl AsRef<Path>, gt_path: impl AsRef<Path>, opts: &MetricOptions) -> Result<MeshMetrics> {
    let recon = crate::io::read_ply(recon_path.as_ref())?;
    let gt = crate::io::read_ply(gt_path.as_ref())?;
    evaluate_meshes(&recon, &gt, opts)
}

// ------------------------------------------------------------------------ depth-map figures

/// The surface-normal error of one depth map (StereoDRNet's supplementary metric): normals
/// from the depth as KinectFusion makes them (the bilateral filter of
/// [`IcpParams`], then the cross product of the differences to the right and
/// lower neighbours, [`vertex_normal`]) against the ground truth's,
/// in degrees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NormalError {
    pub mean_deg: f64,
    pub median_deg: f64,
    /// Share of the compared pixels within 10 degrees.
    pub within_10_deg: f64,
    /// Pixels compared: a normal from the depth, a finite ground-truth normal, and in the mask.
    pub pixels: usize,
}

/// [`NormalError`] of `depth` (metres, 0 = none, `k`'s size) against camera-frame unit normals
/// `gt` (NaN where none), over the pixels where `mask` (when given) is true; `filter` is the
/// bilateral filter applied first (KinectFusion's; `None`: the raw depth's normals).
pub fn normal_error(depth: &[f32], gt: &[[f32; 3]], k: &Intrinsics, mask: Option<&[bool]>, filter: Option<&IcpParams>) -> Result<NormalError> {
    let n = (k.width * k.height) as usize;
    if depth.len() != n || gt.len() != n || mask.is_some_and(|m| m.len() != n) {
        return Err(Error::InvalidArgument(format!("normal error: maps of {} / {} / {:?} pixels for a {}x{} camera", depth.len(), gt.len(), mask.map(|m| m.len()), k.width, k.height)));
    }
    let filtered = filter.map(|p| bilateral(depth, k.width as usize, k.height as usize, p));
    let (_, normals) = vertex_normal(filtered.as_deref().unwrap_or(depth), k);
    let mut err: Vec<f64> = Vec::new();
    for i in 0..n {
        let (c, g) = (normals[i], gt[i]);
        if c[3] == 0.0 || !g.iter().all(|v| v.is_finite()) || mask.is_some_and(|m| !m[i]) {
            continue;
        }
        let d = (c[0] as f64 * g[0] as f64 + c[1] as f64 * g[1] as f64 + c[2] as f64 * g[2] as f64).clamp(-1.0, 1.0);
        err.push(d.acos().to_degrees());
    }
    if err.is_empty() {
        return Ok(NormalError { mean_deg: f64::NAN, median_deg: f64::NAN, within_10_deg: 0.0, pixels: 0 });
    }
    let mean = err.iter().sum::<f64>() / err.len() as f64;
    let within = err.iter().filter(|e| **e <= 10.0).count() as f64 / err.len() as f64;
    err.sort_by(f64::total_cmp);
    Ok(NormalError { mean_deg: mean, median_deg: err[err.len() / 2], within_10_deg: within, pixels: err.len() })
}

/// The part of a ground-truth mesh some view saw: the triangles with a corner or the centroid
/// visible in one of `views` (exact depth, 0 where none; intrinsics `k`; camera-to-world pose)
/// within `tolerance` metres of that view's depth at the nearest pixel, at a depth up to
/// `depth_max`. Scores against it measure completeness over what a reconstruction could have
/// seen.
pub fn visible_part(gt: &Mesh, views: &[(&[f32], Pose)], k: &Intrinsics, tolerance: f64, depth_max: f64) -> Mesh {
    let (w, h) = (k.width as i64, k.height as i64);
    let inv: Vec<(Pose, &[f32])> = views.iter().map(|(d, p)| (p.inverse(), *d)).collect();
    let seen = |p: V3| {
        inv.iter().any(|(t_cw, depth)| {
            let q = t_cw.apply(p);
            let Some([u, v]) = k.project(q) else { return false };
            let (ui, vi) = ((u + 0.5).floor() as i64, (v + 0.5).floor() as i64);
            if ui < 0 || vi < 0 || ui >= w || vi >= h {
                return false;
            }
            let z = depth[(vi * w + ui) as usize] as f64;
            z > 0.0 && z <= depth_max && (q[2] - z).abs() <= tolerance
        })
    };
    let mut keep = Vec::new();
    for t in &gt.triangles {
        let p = t.map(|i| to_f64(gt.positions[i as usize]));
        let c = scale([p[0][0] + p[1][0] + p[2][0], p[0][1] + p[1][1] + p[2][1], p[0][2] + p[1][2] + p[2][2]], 1.0 / 3.0);
        if seen(c) || p.iter().any(|q| seen(*q)) {
            keep.push(*t);
        }
    }
    Mesh { triangles: keep, ..gt.clone() }
}
