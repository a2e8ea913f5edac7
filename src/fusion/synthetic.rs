//! Synthetic RGB-D data with exact ground truth: analytic textured solids, exact rendering,
//! a TUM RGB-D folder writer, the ground-truth mesh and an exact closest-point query.
//!
//! **Scene.** A [`Scene`] is a list of [`Object`]s, each a [`Solid`] (a box turned about the
//! vertical, a sphere, an upright capped cylinder) with a [`Texture`] defined in world
//! coordinates (so colour does not depend on the view). World z is up, metres. One box may
//! be the *support* (a table top): objects whose bottom lies on its top face (within 1 nm)
//! rest on it. The surface of the scene is the boundary of the union of the solids, less
//! what no camera above the support's top can see: the faces an object rests on (its
//! bottom and the footprint it covers on the support are cut away) and the support's
//! underside. Objects must not overlap each other (resting is touching, not overlapping).
//!
//! **Rendering** ([`Scene::render`]): one ray per pixel through the pixel centre (integer
//! coordinates, as in [`super::camera::Intrinsics`]), exact ray-solid intersection in f64; depth is
//! the camera-frame z of the nearest hit (0 where the ray hits nothing), colour the texture
//! there, normal the exact surface normal in the camera frame.
//!
//! **Ground truth.** [`Scene::closest_point`] and [`Scene::signed_distance`] are exact on
//! the scene surface defined above (negative inside a solid), from its analytic patches.
//! [`Scene::ground_truth_mesh`] tessellates the same surface: planar faces exactly (up to
//! f32 rounding), spheres (subdivided icosahedra) and cylinders (prisms) finely, and returns
//! a bound on the distance between the mesh and the true surface (the largest gap between
//! a triangle and its sphere or cylinder, plus f32 rounding of the stored vertices).
//!
//! **Sequences.** [`Orbit`] is a smooth camera path around a target; [`write_sequence`]
//! renders it and writes a TUM RGB-D folder (`rgb/`, `depth/` 16-bit PNGs at the depth
//! scale, `rgb.txt`, `depth.txt`, `groundtruth.txt`, `camera.txt`), the ground-truth mesh
//! (`gt_mesh.ply`) and `synthetic.json` (what was written, the mesh's error bound).
//! [`table_scene`] with [`table_orbit`] is the default: a few objects on a table top seen
//! from 0.6-1.5 m.

use super::camera::{write_camera_file, CameraFile, Intrinsics, Pose};
use super::geom::{add, cross, dot, norm, normalize, scale, sub, V3};
use super::rgbd::{format_frame_list, write_depth_png};
use super::trajectory::{write_tum, StampedPose};
use crate::error::{Error, Result};
use crate::io::{write_bytes_atomic, write_mesh_ply, write_rgb8_png, FloatMap, Mesh, PlyFormat, RgbImage};
use serde::Serialize;
use std::path::Path;

/// A solid primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Solid {
    /// A box with its edges along the world axes turned by `yaw` (radians) about z.
    Box { center: V3, yaw: f64, half: V3 },
    Sphere { center: V3, radius: f64 },
    /// A capped cylinder with its axis along z.
    Cylinder { center: V3, radius: f64, half_height: f64 },
    /// A room: everything outside a box turned by `yaw` about z, seen from inside (the camera is
    /// in the box). Its surface is the box's six faces with their normals pointing into the
    /// room; as a support, objects rest on its floor.
    Room { center: V3, yaw: f64, half: V3 },
}

/// A texture's pattern; `s` below is a smooth function of the world point in [-1, 1].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Pattern {
    /// Squares in x and y (for horizontal surfaces).
    Checker2,
    /// Cubes in x, y and z.
    Checker3,
    /// Bands across x + y, waved.
    Stripes,
    /// One colour, `a` (no texture at all).
    Plain,
    /// A smooth, non-repeating texture: three waves in different directions and scales (about
    /// the period), for surfaces such as wood or paint that stereo matching can hold on to.
    Noise,
}

/// Colour `a + (b - a) * m`, `m = 0.5 + 0.5 * tanh(4 s)` (soft edges, so pixel sampling
/// does not alias much), with the pattern's `s` of the world point at the given period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Texture {
    pub a: [f64; 3],
    pub b: [f64; 3],
    /// Metres (the side of a checker square, the width of a band pair).
    pub period: f64,
    pub pattern: Pattern,
}

impl Texture {
    pub fn color(&self, p: V3) -> [f64; 3] {
        let k = std::f64::consts::PI / self.period;
        let s = match self.pattern {
            Pattern::Checker2 => (k * p[0]).sin() * (k * p[1]).sin(),
            Pattern::Checker3 => (k * p[0]).sin() * (k * p[1]).sin() * (k * p[2] + 0.5).sin(),
            Pattern::Stripes => (k * (p[0] + p[1]) + 0.8 * (3.0 * k * (p[0] - p[1])).sin()).sin(),
            Pattern::Plain => return self.a,
            Pattern::Noise => {
                let w = |a: f64, b: f64, c: f64, f: f64, ph: f64| (k * f * (a * p[0] + b * p[1] + c * p[2]) + ph).sin();
                let base = w(1.0, 0.61, 0.37, 1.0, 0.0) + w(-0.71, 1.3, 0.53, 1.73, 1.3) + w(0.43, -0.89, 1.1, 2.91, 0.7);
                // a finer grain on top, warped by the coarse waves
                (base + 0.7 * w(0.83, 0.29, -1.2, 5.3, 2.0 * base)) / 2.5
            }
        };
        let m = 0.5 + 0.5 * (4.0 * s).tanh();
        [0, 1, 2].map(|c| self.a[c] + (self.b[c] - self.a[c]) * m)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    pub name: String,
    pub solid: Solid,
    pub texture: Texture,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub objects: Vec<Object>,
    /// Index of the box the others may rest on (see the module doc).
    pub support: Option<usize>,
}

/// A point of the scene surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    pub point: V3,
    /// Outward unit normal of the patch the point is on.
    pub normal: V3,
    pub object: usize,
    /// Distance from the query point.
    pub distance: f64,
}

/// A rendered view. Pixels are row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    /// Camera-frame z of the hit, metres; 0 where nothing is hit.
    pub depth: FloatMap,
    /// Texture colour in [0, 1]; black where nothing is hit.
    pub color: RgbImage,
    /// Unit surface normal in the camera frame (pointing to the camera); NaN where nothing is hit.
    pub normal: Vec<[f32; 3]>,
    /// Index of the object hit, -1 where none.
    pub object: Vec<i32>,
}

/// The ground-truth mesh with its bound.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    pub mesh: Mesh,
    /// Every point of the mesh is within this distance (metres) of the true surface and
    /// every point of the true surface within it of the mesh.
    pub error_bound: f64,
}

// ---------------------------------------------------------------------------------- solids

/// `v` turned by `yaw` about z.
fn rz(yaw: f64, v: V3) -> V3 {
    if yaw == 0.0 {
        return v;
    }
    let (s, c) = yaw.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
}

fn e(k: usize) -> V3 {
    let mut v = [0.0; 3];
    v[k] = 1.0;
    v
}

impl Solid {
    /// Nearest hit of the ray `o + s d` with `s > 0` (the ray starting outside the solid):
    /// `(s, outward normal)`.
    pub fn intersect(&self, o: V3, d: V3) -> Option<(f64, V3)> {
        match *self {
            Solid::Box { center, yaw, half } => {
                let q0 = rz(-yaw, sub(o, center));
                let qd = rz(-yaw, d);
                let (mut tn, mut tf) = (f64::NEG_INFINITY, f64::INFINITY);
                let mut n = [0.0; 3];
                for k in 0..3 {
                    if qd[k] == 0.0 {
                        if q0[k].abs() > half[k] {
                            return None;
                        }
                        continue;
                    }
                    let t1 = (-half[k] - q0[k]) / qd[k];
                    let t2 = (half[k] - q0[k]) / qd[k];
                    let (lo, hi, sign) = if t1 < t2 { (t1, t2, -1.0) } else { (t2, t1, 1.0) };
                    if lo > tn {
                        tn = lo;
                        n = scale(e(k), sign);
                    }
                    tf = tf.min(hi);
                }
                (tn <= tf && tn > 0.0).then(|| (tn, rz(yaw, n)))
            }
            Solid::Room { center, yaw, half } => {
                // the ray must start inside the box; it meets the nearest face it leaves through
                let q0 = rz(-yaw, sub(o, center));
                if (0..3).any(|k| q0[k].abs() >= half[k]) {
                    return None;
                }
                let qd = rz(-yaw, d);
                let mut best: Option<(f64, V3)> = None;
                for k in 0..3 {
                    if qd[k] == 0.0 {
                        continue;
                    }
                    let wall = half[k].copysign(qd[k]);
                    let t = (wall - q0[k]) / qd[k];
                    if t > 0.0 && best.is_none_or(|b| t < b.0) {
                        best = Some((t, scale(e(k), -qd[k].signum())));
                    }
                }
                best.map(|(t, n)| (t, rz(yaw, n)))
            }
            Solid::Sphere { center, radius } => {
                let oc = sub(o, center);
                let a = dot(d, d);
                let b = dot(oc, d);
                let c = dot(oc, oc) - radius * radius;
                let disc = b * b - a * c;
                if disc < 0.0 || c <= 0.0 {
                    return None;
                }
                let q = -(b + b.signum() * disc.sqrt());
                let (s1, s2) = (q / a, c / q);
                let s = [s1, s2].into_iter().filter(|s| *s > 0.0).fold(f64::INFINITY, f64::min);
                s.is_finite().then(|| (s, normalize(sub(add(o, scale(d, s)), center))))
            }
            Solid::Cylinder { center, radius, half_height } => {
                let q0 = sub(o, center);
                let mut best: Option<(f64, V3)> = None;
                let mut consider = |s: f64, n: V3| {
                    if s > 0.0 && best.is_none_or(|b| s < b.0) {
                        best = Some((s, n));
                    }
                };
                let a = d[0] * d[0] + d[1] * d[1];
                if a > 0.0 {
                    let b = q0[0] * d[0] + q0[1] * d[1];
                    let c = q0[0] * q0[0] + q0[1] * q0[1] - radius * radius;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let q = -(b + if b >= 0.0 { 1.0 } else { -1.0 } * disc.sqrt());
                        for s in [q / a, if q != 0.0 { c / q } else { f64::NAN }] {
                            let z = q0[2] + s * d[2];
                            if s.is_finite() && z.abs() <= half_height {
                                let p = add(q0, scale(d, s));
                                consider(s, normalize([p[0], p[1], 0.0]));
                            }
                        }
                    }
                }
                if d[2] != 0.0 {
                    for zc in [half_height, -half_height] {
                        let s = (zc - q0[2]) / d[2];
                        let p = add(q0, scale(d, s));
                        if p[0] * p[0] + p[1] * p[1] <= radius * radius {
                            consider(s, [0.0, 0.0, zc.signum()]);
                        }
                    }
                }
                best
            }
        }
    }

    /// Whether `p` is strictly inside.
    pub fn contains(&self, p: V3) -> bool {
        match *self {
            Solid::Box { center, yaw, half } => {
                let q = rz(-yaw, sub(p, center));
                (0..3).all(|k| q[k].abs() < half[k])
            }
            Solid::Sphere { center, radius } => dot(sub(p, center), sub(p, center)) < radius * radius,
            Solid::Cylinder { center, radius, half_height } => {
                let q = sub(p, center);
                q[0] * q[0] + q[1] * q[1] < radius * radius && q[2].abs() < half_height
            }
            Solid::Room { center, yaw, half } => {
                let q = rz(-yaw, sub(p, center));
                (0..3).any(|k| q[k].abs() > half[k])
            }
        }
    }

    fn bottom(&self) -> f64 {
        match *self {
            Solid::Box { center, half, .. } | Solid::Room { center, half, .. } => center[2] - half[2],
            Solid::Sphere { center, radius } => center[2] - radius,
            Solid::Cylinder { center, half_height, .. } => center[2] - half_height,
        }
    }

    fn check(&self) -> std::result::Result<(), String> {
        let (vals, sizes): (Vec<f64>, Vec<f64>) = match *self {
            Solid::Box { center, yaw, half } | Solid::Room { center, yaw, half } => ([&center[..], &[yaw], &half[..]].concat(), half.to_vec()),
            Solid::Sphere { center, radius } => ([&center[..], &[radius]].concat(), vec![radius]),
            Solid::Cylinder { center, radius, half_height } => ([&center[..], &[radius, half_height]].concat(), vec![radius, half_height]),
        };
        if !vals.iter().all(|v| v.is_finite()) || !sizes.iter().all(|s| *s > 0.0) {
            return Err(format!("{self:?}: needs finite values and positive sizes"));
        }
        Ok(())
    }
}

// --------------------------------------------------------------------------------- patches

/// A hole cut in a rectangle patch, in the patch's (u, v) coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Hole {
    /// A rectangle turned by `yaw` relative to the patch's axes.
    Rect { c: [f64; 2], yaw: f64, half: [f64; 2] },
    Disc { c: [f64; 2], r: f64 },
}

impl Hole {
    fn contains(&self, a: f64, b: f64) -> bool {
        match *self {
            Hole::Rect { c, yaw, half } => {
                let q = rz(-yaw, [a - c[0], b - c[1], 0.0]);
                q[0].abs() < half[0] && q[1].abs() < half[1]
            }
            Hole::Disc { c, r } => (a - c[0]).powi(2) + (b - c[1]).powi(2) < r * r,
        }
    }

    /// The point of the hole's outline nearest to `(a, b)`, a point inside the hole.
    fn nearest_outline(&self, a: f64, b: f64) -> [f64; 2] {
        match *self {
            Hole::Rect { c, yaw, half } => {
                let mut q = rz(-yaw, [a - c[0], b - c[1], 0.0]);
                if half[0] - q[0].abs() <= half[1] - q[1].abs() {
                    q[0] = half[0].copysign(q[0]);
                } else {
                    q[1] = half[1].copysign(q[1]);
                }
                let w = rz(yaw, q);
                [c[0] + w[0], c[1] + w[1]]
            }
            Hole::Disc { c, r } => {
                let (x, y) = (a - c[0], b - c[1]);
                let l = x.hypot(y);
                let (x, y) = if l > 0.0 { (x / l, y / l) } else { (1.0, 0.0) };
                [c[0] + r * x, c[1] + r * y]
            }
        }
    }
}

/// An analytic piece of the scene surface.
#[derive(Clone, Debug, PartialEq)]
enum Patch {
    /// Rectangle `c + a u + b v`, |a| <= hu, |b| <= hv, outward normal `n = u x v`, less holes.
    Rect { c: V3, u: V3, v: V3, n: V3, hu: f64, hv: f64, holes: Vec<Hole>, object: usize },
    /// A horizontal disc (cylinder cap), normal +z or -z.
    Disc { c: V3, n: V3, r: f64, object: usize },
    /// The side of an upright cylinder.
    CylSide { c: V3, r: f64, hh: f64, object: usize },
    Sphere { c: V3, r: f64, object: usize },
}

impl Patch {
    fn object(&self) -> usize {
        match self {
            Patch::Rect { object, .. } | Patch::Disc { object, .. } | Patch::CylSide { object, .. } | Patch::Sphere { object, .. } => *object,
        }
    }

    /// The closest point and the normal there.
    fn closest(&self, p: V3) -> (V3, V3) {
        match self {
            Patch::Rect { c, u, v, n, hu, hv, holes, .. } => {
                let q = sub(p, *c);
                let mut a = dot(q, *u).clamp(-hu, *hu);
                let mut b = dot(q, *v).clamp(-hv, *hv);
                if let Some(h) = holes.iter().find(|h| h.contains(a, b)) {
                    [a, b] = h.nearest_outline(a, b);
                }
                (add(*c, add(scale(*u, a), scale(*v, b))), *n)
            }
            Patch::Disc { c, n, r, .. } => {
                let q = sub(p, *c);
                let (mut x, mut y) = (q[0], q[1]);
                let l = x.hypot(y);
                if l > *r {
                    x *= r / l;
                    y *= r / l;
                }
                ([c[0] + x, c[1] + y, c[2]], *n)
            }
            Patch::CylSide { c, r, hh, .. } => {
                let q = sub(p, *c);
                let l = q[0].hypot(q[1]);
                let dir = if l > 0.0 { [q[0] / l, q[1] / l, 0.0] } else { [1.0, 0.0, 0.0] };
                (add(*c, [r * dir[0], r * dir[1], q[2].clamp(-hh, *hh)]), dir)
            }
            Patch::Sphere { c, r, .. } => {
                let dir = normalize(sub(p, *c));
                let dir = if dir == [0.0; 3] { [0.0, 0.0, 1.0] } else { dir };
                (add(*c, scale(dir, *r)), dir)
            }
        }
    }
}

// ------------------------------------------------------------------------------------ scene

impl Scene {
    /// The scene moved by `d`.
    pub fn translated(mut self, d: V3) -> Scene {
        for o in self.objects.iter_mut() {
            match &mut o.solid {
                Solid::Box { center, .. } | Solid::Sphere { center, .. } | Solid::Cylinder { center, .. } | Solid::Room { center, .. } => *center = add(*center, d),
            }
        }
        self
    }

    /// Checks the solids' values, the support, and that no two objects overlap.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidArgument(format!("synthetic scene: {m}")));
        if self.objects.is_empty() {
            return bad("no objects".into());
        }
        for o in &self.objects {
            if let Err(m) = o.solid.check() {
                return bad(format!("object '{}': {m}", o.name));
            }
            if o.texture.period.is_nan() || o.texture.period <= 0.0 {
                return bad(format!("object '{}': texture period must be positive", o.name));
            }
        }
        if let Some(s) = self.support {
            if !matches!(self.objects.get(s).map(|o| o.solid), Some(Solid::Box { .. } | Solid::Room { .. })) {
                return bad(format!("support {s} is not a box or room of the scene"));
            }
        }
        // overlap: a point well inside one solid inside another (sampled along the axes)
        for (i, a) in self.objects.iter().enumerate() {
            for (j, b) in self.objects.iter().enumerate() {
                if i != j && probe_points(&a.solid).iter().any(|p| b.solid.contains(*p)) {
                    return bad(format!("objects '{}' and '{}' overlap", a.name, b.name));
                }
            }
        }
        Ok(())
    }

    /// Whether object `i` rests on the support (see the module doc).
    fn rests(&self, i: usize) -> bool {
        let Some(s) = self.support else { return false };
        let top = match self.objects[s].solid {
            Solid::Box { center, half, .. } => center[2] + half[2],
            Solid::Room { center, half, .. } => center[2] - half[2],
            _ => return false,
        };
        i != s && (self.objects[i].solid.bottom() - top).abs() < 1e-9
    }

    /// The scene surface as analytic patches.
    fn patches(&self) -> Vec<Patch> {
        let mut out = Vec::new();
        for (i, o) in self.objects.iter().enumerate() {
            let rests = self.rests(i);
            match o.solid {
                Solid::Box { center, yaw, half } => {
                    for k in 0..3 {
                        for sign in [1.0, -1.0] {
                            if k == 2 && sign < 0.0 && (rests || self.support == Some(i)) {
                                continue;
                            }
                            let (ku, kv) = if sign > 0.0 { ((k + 1) % 3, (k + 2) % 3) } else { ((k + 2) % 3, (k + 1) % 3) };
                            let n = rz(yaw, scale(e(k), sign));
                            let c = add(center, scale(n, half[k]));
                            let (u, v) = (rz(yaw, e(ku)), rz(yaw, e(kv)));
                            let holes = if k == 2 && sign > 0.0 && self.support == Some(i) { self.footprints(i, c, u, v, yaw) } else { Vec::new() };
                            out.push(Patch::Rect { c, u, v, n, hu: half[ku], hv: half[kv], holes, object: i });
                        }
                    }
                }
                Solid::Room { center, yaw, half } => {
                    for k in 0..3 {
                        for sign in [1.0, -1.0] {
                            // the face at sign * half[k] along axis k, its normal into the room
                            let n = rz(yaw, scale(e(k), -sign));
                            let (ku, kv) = if sign > 0.0 { ((k + 2) % 3, (k + 1) % 3) } else { ((k + 1) % 3, (k + 2) % 3) };
                            let c = add(center, rz(yaw, scale(e(k), sign * half[k])));
                            let (u, v) = (rz(yaw, e(ku)), rz(yaw, e(kv)));
                            let floor = k == 2 && sign < 0.0 && self.support == Some(i);
                            let holes = if floor { self.footprints(i, c, u, v, yaw) } else { Vec::new() };
                            out.push(Patch::Rect { c, u, v, n, hu: half[ku], hv: half[kv], holes, object: i });
                        }
                    }
                }
                Solid::Sphere { center, radius } => out.push(Patch::Sphere { c: center, r: radius, object: i }),
                Solid::Cylinder { center, radius, half_height } => {
                    out.push(Patch::CylSide { c: center, r: radius, hh: half_height, object: i });
                    out.push(Patch::Disc { c: add(center, [0.0, 0.0, half_height]), n: [0.0, 0.0, 1.0], r: radius, object: i });
                    if !rests {
                        out.push(Patch::Disc { c: add(center, [0.0, 0.0, -half_height]), n: [0.0, 0.0, -1.0], r: radius, object: i });
                    }
                }
            }
        }
        out
    }

    /// The footprints of the objects resting on the support `s`, in the (u, v) coordinates
    /// of its top face (centre `c`, turned by `yaw`).
    fn footprints(&self, s: usize, c: V3, u: V3, v: V3, yaw: f64) -> Vec<Hole> {
        let mut holes = Vec::new();
        for (i, o) in self.objects.iter().enumerate() {
            if i == s || !self.rests(i) {
                continue;
            }
            let uv = |p: V3| [dot(sub(p, c), u), dot(sub(p, c), v)];
            match o.solid {
                Solid::Box { center, yaw: y, half } => holes.push(Hole::Rect { c: uv(center), yaw: y - yaw, half: [half[0], half[1]] }),
                Solid::Cylinder { center, radius, .. } => holes.push(Hole::Disc { c: uv(center), r: radius }),
                Solid::Sphere { .. } | Solid::Room { .. } => {} // a sphere touches in one point
            }
        }
        holes
    }

    /// The nearest hit of the ray `o + s d`, `s > 0`: `(s, outward normal, object)`.
    pub fn intersect(&self, o: V3, d: V3) -> Option<(f64, V3, usize)> {
        let mut best: Option<(f64, V3, usize)> = None;
        for (i, ob) in self.objects.iter().enumerate() {
            if let Some((s, n)) = ob.solid.intersect(o, d) {
                if best.is_none_or(|b| s < b.0) {
                    best = Some((s, n, i));
                }
            }
        }
        best
    }

    /// Renders the view of a camera with intrinsics `k` at pose `pose` (camera-to-world).
    pub fn render(&self, k: &Intrinsics, pose: &Pose) -> View {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut depth = vec![0.0f32; w * h];
        let mut color = vec![0.0f32; w * h * 3];
        let mut normal = vec![[f32::NAN; 3]; w * h];
        let mut object = vec![-1i32; w * h];
        let inv = pose.inverse();
        for y in 0..h {
            for x in 0..w {
                let ray = [(x as f64 - k.cx) / k.fx, (y as f64 - k.cy) / k.fy, 1.0];
                let d = pose.rotate(ray);
                let Some((s, n, i)) = self.intersect(pose.t, d) else { continue };
                let p = add(pose.t, scale(d, s));
                let idx = y * w + x;
                depth[idx] = s as f32;
                let c = self.objects[i].texture.color(p);
                color[idx * 3..idx * 3 + 3].copy_from_slice(&[c[0] as f32, c[1] as f32, c[2] as f32]);
                let nc = inv.rotate(n);
                normal[idx] = [nc[0] as f32, nc[1] as f32, nc[2] as f32];
                object[idx] = i as i32;
            }
        }
        View { depth: FloatMap { width: w, height: h, data: depth }, color: RgbImage { width: w, height: h, data: color }, normal, object }
    }

    /// The point of the scene surface closest to `p` (exact; see the module doc).
    pub fn closest_point(&self, p: V3) -> SurfacePoint {
        let mut best = SurfacePoint { point: p, normal: [0.0; 3], object: 0, distance: f64::INFINITY };
        for patch in self.patches() {
            let (q, n) = patch.closest(p);
            let d = norm(sub(p, q));
            if d < best.distance {
                best = SurfacePoint { point: q, normal: n, object: patch.object(), distance: d };
            }
        }
        best
    }

    /// Distance to the scene surface, negative inside a solid.
    pub fn signed_distance(&self, p: V3) -> f64 {
        let d = self.closest_point(p).distance;
        if self.objects.iter().any(|o| o.solid.contains(p)) {
            -d
        } else {
            d
        }
    }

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

/// A few points well inside a solid (centre and half-way along each axis), for overlap checks.
fn probe_points(s: &Solid) -> Vec<V3> {
    let (c, ext): (V3, V3) = match *s {
        Solid::Box { center, yaw, half } => {
            let mut p = vec![center];
            for (k, h) in half.iter().enumerate() {
                for sgn in [-0.9, 0.9] {
                    p.push(add(center, rz(yaw, scale(e(k), sgn * h))));
                }
            }
            return p;
        }
        Solid::Sphere { center, radius } => (center, [radius * 0.9; 3]),
        Solid::Cylinder { center, radius, half_height } => (center, [radius * 0.9, radius * 0.9, half_height * 0.9]),
        Solid::Room { center, yaw, half } => {
            // just outside each face: inside the room's solid
            let mut p = Vec::new();
            for (k, h) in half.iter().enumerate() {
                for sgn in [-1.02, 1.02] {
                    p.push(add(center, rz(yaw, scale(e(k), sgn * h))));
                }
            }
            return p;
        }
    };
    let mut p = vec![c];
    for (k, x) in ext.iter().enumerate() {
        for sgn in [-1.0, 1.0] {
            p.push(add(c, scale(e(k), sgn * x)));
        }
    }
    p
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

// ---------------------------------------------------------------------------- camera path

/// A camera-to-world pose at `eye` looking at `target`, world `up` pointing up in the image
/// (camera x right, y down, z forward).
pub fn look_at(eye: V3, target: V3, up: V3) -> Result<Pose> {
    let z = normalize(sub(target, eye));
    let x = normalize(cross(z, up));
    if z == [0.0; 3] || x == [0.0; 3] || !eye.iter().chain(&target).all(|v| v.is_finite()) {
        return Err(Error::InvalidArgument(format!("look_at: eye {eye:?}, target {target:?} and up {up:?} give no view direction")));
    }
    let y = cross(z, x);
    Ok(Pose { r: [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]], t: eye })
}

/// A smooth path around a target: at parameter `s` in [0, 1] the camera is at angle
/// `start + sweep s` about the vertical through `target`, at horizontal distance
/// `radius + radius_wobble sin(4 pi s)` and height `height + height_wobble sin(2 pi s + 0.5)`
/// above the target, looking at the target moved by `look_wobble` (sin, cos of 6 pi s in
/// x and y).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Orbit {
    pub target: V3,
    pub radius: f64,
    pub radius_wobble: f64,
    pub height: f64,
    pub height_wobble: f64,
    pub start: f64,
    pub sweep: f64,
    pub look_wobble: f64,
}

impl Orbit {
    pub fn pose(&self, s: f64) -> Result<Pose> {
        let tau = 2.0 * std::f64::consts::PI;
        let a = self.start + self.sweep * s;
        let r = self.radius + self.radius_wobble * (2.0 * tau * s).sin();
        let h = self.height + self.height_wobble * (tau * s + 0.5).sin();
        let eye = add(self.target, [r * a.cos(), r * a.sin(), h]);
        let look = add(self.target, [self.look_wobble * (3.0 * tau * s).sin(), self.look_wobble * (3.0 * tau * s).cos(), 0.0]);
        look_at(eye, look, [0.0, 0.0, 1.0])
    }

    /// `frames` poses evenly along the path, timestamped at `fps` from `t0` seconds
    /// (rounded to microseconds, so they print and read back exactly).
    pub fn poses(&self, frames: usize, fps: f64, t0: f64) -> Result<Vec<StampedPose>> {
        (0..frames)
            .map(|i| {
                let s = if frames > 1 { i as f64 / (frames - 1) as f64 } else { 0.0 };
                let timestamp = ((t0 + i as f64 / fps) * 1e6).round() / 1e6;
                Ok(StampedPose { timestamp, pose: self.pose(s)? })
            })
            .collect()
    }
}

fn tex(a: [f64; 3], b: [f64; 3], period: f64, pattern: Pattern) -> Texture {
    Texture { a, b, period, pattern }
}

/// Where [`table_scene`] and [`table_orbit`] put the centre of the table top: off the voxel
/// lattice of every usual voxel size (1, 2, 4, 5, 10 mm), so no face of the scene lies on a
/// lattice plane (a face on a lattice plane is a special case for marching cubes, not what
/// real data gives a benchmark).
pub const TABLE_ORIGIN: V3 = [0.00061, -0.00043, 0.00037];

/// The default scene: a table top (1.0 x 0.8 x 0.04 m, its top at height
/// `TABLE_ORIGIN[2]`) with a box, a cube, an upright cylinder and a sphere standing on it
/// and a small ball on the box. Positions below are relative to [`TABLE_ORIGIN`].
pub fn table_scene() -> Scene {
    let obj = |name: &str, solid, texture| Object { name: name.to_string(), solid, texture };
    Scene {
        objects: vec![
            obj(
                "table",
                Solid::Box { center: [0.0, 0.0, -0.02], yaw: 0.0, half: [0.5, 0.4, 0.02] },
                tex([0.55, 0.36, 0.2], [0.85, 0.7, 0.5], 0.05, Pattern::Checker2),
            ),
            obj(
                "box",
                Solid::Box { center: [-0.15, 0.08, 0.06], yaw: 0.35, half: [0.12, 0.07, 0.06] },
                tex([0.15, 0.3, 0.75], [0.9, 0.9, 0.95], 0.03, Pattern::Stripes),
            ),
            obj(
                "cube",
                Solid::Box { center: [0.17, -0.12, 0.045], yaw: -0.6, half: [0.045; 3] },
                tex([0.8, 0.15, 0.1], [0.95, 0.85, 0.2], 0.02, Pattern::Checker3),
            ),
            obj(
                "cylinder",
                Solid::Cylinder { center: [-0.1, -0.17, 0.1], radius: 0.05, half_height: 0.1 },
                tex([0.1, 0.55, 0.25], [0.85, 0.95, 0.8], 0.025, Pattern::Stripes),
            ),
            obj(
                "sphere",
                Solid::Sphere { center: [0.16, 0.14, 0.07], radius: 0.07 },
                tex([0.45, 0.1, 0.6], [0.95, 0.8, 0.95], 0.03, Pattern::Checker3),
            ),
            obj(
                "ball",
                Solid::Sphere { center: [-0.15, 0.08, 0.155], radius: 0.035 },
                tex([0.9, 0.5, 0.05], [0.2, 0.2, 0.2], 0.02, Pattern::Checker3),
            ),
        ],
        support: Some(0),
    }
    .translated(TABLE_ORIGIN)
}

/// The default path for [`table_scene`]: once around the table, 0.7-1.0 m out and 0.3-0.6 m
/// above the objects, so they are 0.6-1.5 m from the camera.
pub fn table_orbit() -> Orbit {
    Orbit {
        target: add(TABLE_ORIGIN, [0.0, 0.0, 0.06]),
        radius: 0.85,
        radius_wobble: 0.15,
        height: 0.45,
        height_wobble: 0.15,
        start: -std::f64::consts::FRAC_PI_2,
        sweep: 2.0 * std::f64::consts::PI,
        look_wobble: 0.03,
    }
}

/// TUM-like intrinsics for an image of the given size (fx = fy = 525 at 640 px wide, the
/// principal point at the centre).
pub fn default_intrinsics(width: u32, height: u32) -> Intrinsics {
    let f = 525.0 * width as f64 / 640.0;
    Intrinsics { fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0, width, height }
}

// -------------------------------------------------------------------------------- writing

/// What [`write_sequence`] wrote (also saved as `synthetic.json` in the folder).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SequenceInfo {
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub depth_scale: f64,
    pub objects: Vec<String>,
    /// The ground-truth mesh file, in the folder.
    pub gt_mesh: String,
    pub gt_triangles: usize,
    /// Distance bound between the GT mesh and the true surface (metres).
    pub gt_error_bound_m: f64,
    /// Camera-to-object distances over the sequence (metres: nearest and farthest hit).
    pub depth_min_m: f64,
    pub depth_max_m: f64,
    /// Share of pixels with depth, over all frames.
    pub valid_fraction: f64,
}

/// Renders `poses` of `scene` with `k` and writes a TUM RGB-D folder at `dir` (created if
/// needed) with the GT mesh tessellated within `tolerance` metres (see the module doc).
/// `progress` is called after each frame with (done, total).
pub fn write_sequence(
    dir: impl AsRef<Path>,
    scene: &Scene,
    k: &Intrinsics,
    poses: &[StampedPose],
    depth_scale: f64,
    tolerance: f64,
    mut progress: impl FnMut(usize, usize),
) -> Result<SequenceInfo> {
    let dir = dir.as_ref();
    k.validate()?;
    scene.validate()?;
    if poses.is_empty() {
        return Err(Error::InvalidArgument("a sequence needs at least one pose".into()));
    }
    let io = |p: &Path, e: std::io::Error| Error::Io { path: p.to_path_buf(), source: e };
    for sub in ["rgb", "depth"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| io(&dir.join(sub), e))?;
    }
    let gt = scene.ground_truth_mesh(tolerance, 0.05)?;
    write_mesh_ply(dir.join("gt_mesh.ply"), &gt.mesh, PlyFormat::BinaryLittleEndian)?;
    let (mut rgb_list, mut depth_list) = (Vec::new(), Vec::new());
    let (mut zmin, mut zmax, mut valid) = (f64::INFINITY, 0.0f64, 0usize);
    for (i, sp) in poses.iter().enumerate() {
        let view = scene.render(k, &sp.pose);
        for &z in &view.depth.data {
            if z > 0.0 {
                zmin = zmin.min(z as f64);
                zmax = zmax.max(z as f64);
                valid += 1;
            }
        }
        let name = format!("{:.6}.png", sp.timestamp);
        let rgb8: Vec<u8> = view.color.data.iter().map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect();
        write_rgb8_png(dir.join("rgb").join(&name), view.color.width, view.color.height, &rgb8)?;
        write_depth_png(dir.join("depth").join(&name), &view.depth, depth_scale)?;
        rgb_list.push((sp.timestamp, format!("rgb/{name}")));
        depth_list.push((sp.timestamp, format!("depth/{name}")));
        progress(i + 1, poses.len());
    }
    write_bytes_atomic(&dir.join("rgb.txt"), format_frame_list("colour images (synthetic)", &rgb_list).as_bytes())?;
    write_bytes_atomic(&dir.join("depth.txt"), format_frame_list(&format!("depth images (synthetic), 16-bit, {depth_scale} per metre"), &depth_list).as_bytes())?;
    write_tum(dir.join("groundtruth.txt"), poses)?;
    write_camera_file(dir.join("camera.txt"), &CameraFile { intrinsics: *k, depth_scale, baseline: None })?;
    let info = SequenceInfo {
        frames: poses.len(),
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        depth_scale,
        objects: scene.objects.iter().map(|o| o.name.clone()).collect(),
        gt_mesh: "gt_mesh.ply".into(),
        gt_triangles: gt.mesh.triangle_count(),
        gt_error_bound_m: gt.error_bound,
        depth_min_m: if zmin.is_finite() { zmin } else { 0.0 },
        depth_max_m: zmax,
        valid_fraction: valid as f64 / (poses.len() as f64 * k.width as f64 * k.height as f64),
    };
    let json = serde_json::to_string_pretty(&info).map_err(|e| Error::InvalidArgument(format!("synthetic.json: {e}")))?;
    write_bytes_atomic(&dir.join("synthetic.json"), format!("{json}\n").as_bytes())?;
    Ok(info)
}

// ---------------------------------------------------------------------------- stereo video

/// The world direction towards the light of the stereo renderings' shading.
pub const LIGHT_DIR: V3 = [0.32, -0.45, 0.83];
/// Share of the colour a surface facing away from the light keeps.
pub const AMBIENT: f64 = 0.55;

/// How stereo frames are rendered ([`Scene::render_stereo`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StereoRender {
    /// Colour samples per pixel side (the colour is their mean, so edges are antialiased as a
    /// camera's are); depth, disparity, normals and occlusion are the pixel centre's.
    pub supersample: u32,
    /// Lambertian shading under a light from [`LIGHT_DIR`]: `colour (AMBIENT + (1 - AMBIENT)
    /// max(0, n . l))`, the same in both views (no specular light, so the views agree).
    pub shading: bool,
    /// Standard deviation of the Gaussian noise added to each view's colour (units of [0, 1]),
    /// seeded by `seed`, the frame and the view.
    pub noise: f64,
    pub seed: u64,
}

impl Default for StereoRender {
    fn default() -> Self {
        StereoRender { supersample: 2, shading: true, noise: 1.5 / 255.0, seed: 1 }
    }
}

/// One rendered stereo frame with its exact ground truth (row-major, row 0 at the top).
#[derive(Clone, Debug, PartialEq)]
pub struct StereoFrame {
    /// The left view: depth (z), colour, camera-frame normals, object ids.
    pub left: View,
    pub right: RgbImage,
    /// Left-view disparity `fx B / z` in pixels; 0 where nothing is hit.
    pub disparity: FloatMap,
    /// 1 where the left pixel's surface point is not seen by the right camera (hidden behind
    /// something, or outside its image) or nothing is hit; 0 where it is seen.
    pub occlusion: Vec<u8>,
}

/// The right camera of a rectified rig: the left camera moved by `baseline` metres along its
/// x axis (same intrinsics and orientation).
pub fn right_pose(left: &Pose, baseline: f64) -> Pose {
    Pose { r: left.r, t: left.apply([baseline, 0.0, 0.0]) }
}

/// A standard normal sample from two uniform ones (Box-Muller).
fn gauss(rng: &mut super::geom::SplitMix64) -> f64 {
    let u1 = rng.next_f64().max(1e-300);
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

impl Scene {
    /// The colour seen along the ray `o + s d` (black where nothing is hit), shaded as `opts` asks.
    fn ray_color(&self, o: V3, d: V3, opts: &StereoRender) -> [f64; 3] {
        let Some((s, n, i)) = self.intersect(o, d) else { return [0.0; 3] };
        let c = self.objects[i].texture.color(add(o, scale(d, s)));
        if !opts.shading {
            return c;
        }
        let l = normalize(LIGHT_DIR);
        let f = AMBIENT + (1.0 - AMBIENT) * dot(n, l).max(0.0);
        c.map(|v| v * f)
    }

    /// The colour image from `pose`, supersampled and shaded as `opts` asks, with its noise
    /// (seeded by `seed`).
    pub fn render_color(&self, k: &Intrinsics, pose: &Pose, opts: &StereoRender, seed: u64) -> RgbImage {
        let (w, h) = (k.width as usize, k.height as usize);
        let ss = opts.supersample.max(1) as usize;
        let mut data = vec![0.0f32; 3 * w * h];
        let mut rng = super::geom::SplitMix64(seed);
        for y in 0..h {
            for x in 0..w {
                let mut acc = [0.0f64; 3];
                for sy in 0..ss {
                    for sx in 0..ss {
                        let u = x as f64 + (sx as f64 + 0.5) / ss as f64 - 0.5;
                        let v = y as f64 + (sy as f64 + 0.5) / ss as f64 - 0.5;
                        let d = pose.rotate([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0]);
                        let c = self.ray_color(pose.t, d, opts);
                        for ch in 0..3 {
                            acc[ch] += c[ch];
                        }
                    }
                }
                let i = 3 * (y * w + x);
                for ch in 0..3 {
                    let noise = if opts.noise > 0.0 { opts.noise * gauss(&mut rng) } else { 0.0 };
                    data[i + ch] = (acc[ch] / (ss * ss) as f64 + noise).clamp(0.0, 1.0) as f32;
                }
            }
        }
        RgbImage { width: w, height: h, data }
    }

    /// A rectified stereo frame: the left camera at `pose`, the right one `baseline` metres to
    /// its right ([`right_pose`]), both with intrinsics `k`; `frame` seeds the noise.
    pub fn render_stereo(&self, k: &Intrinsics, baseline: f64, pose: &Pose, opts: &StereoRender, frame: u64) -> StereoFrame {
        let mut left = self.render(k, pose);
        let seed = |view: u64| opts.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ frame.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ view;
        left.color = self.render_color(k, pose, opts, seed(1));
        let rp = right_pose(pose, baseline);
        let right = self.render_color(k, &rp, opts, seed(2));
        let (w, h) = (k.width as usize, k.height as usize);
        let mut disparity = vec![0.0f32; w * h];
        let mut occlusion = vec![1u8; w * h];
        let inv_r = rp.inverse();
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let z = left.depth.data[i] as f64;
                if z <= 0.0 {
                    continue;
                }
                disparity[i] = (k.fx * baseline / z) as f32;
                let p = pose.apply(k.unproject(x as f64, y as f64, z));
                let pr = inv_r.apply(p);
                let Some([ur, _]) = k.project(pr) else { continue };
                if ur < -0.5 || ur > w as f64 - 0.5 {
                    continue;
                }
                let d = sub(p, rp.t);
                let seen = self.intersect(rp.t, d).is_none_or(|(s, _, _)| s >= 1.0 - 1e-6);
                occlusion[i] = (!seen) as u8;
            }
        }
        StereoFrame { left, right, disparity: FloatMap { width: w, height: h, data: disparity }, occlusion }
    }
}

/// Where [`room_scene`] puts its floor's centre: off the voxel lattice of the usual voxel sizes
/// (see [`TABLE_ORIGIN`]).
pub const ROOM_ORIGIN: V3 = [0.00071, -0.00053, 0.00029];

/// A furnished room (4.6 x 4.0 x 2.6 m, floor at height `ROOM_ORIGIN[2]`) for stereo video:
/// nearly textureless walls (a faint paint texture), a striped rug (a repeated pattern), a
/// table on four thin legs with a ball, a vase and a cube on it, a textureless cabinet, a
/// shelf with a fine checker (repeated), a ball and a bin on the floor, and a floor lamp
/// (a thin pole on a base under a round shade). Positions below are relative to
/// [`ROOM_ORIGIN`]; the table top's centre is [`ROOM_TABLE`].
pub fn room_scene() -> Scene {
    let obj = |name: &str, solid, texture| Object { name: name.to_string(), solid, texture };
    let mut objects = vec![
        obj(
            "room",
            Solid::Room { center: [0.0, 0.0, 1.3], yaw: 0.0, half: [2.3, 2.0, 1.3] },
            tex([0.78, 0.76, 0.72], [0.86, 0.84, 0.8], 0.35, Pattern::Noise),
        ),
        obj("rug", Solid::Box { center: [0.9, -0.65, 0.005], yaw: 0.2, half: [0.8, 0.5, 0.005] }, tex([0.55, 0.12, 0.1], [0.9, 0.8, 0.6], 0.06, Pattern::Stripes)),
        obj("table", Solid::Box { center: [ROOM_TABLE[0], ROOM_TABLE[1], 0.74], yaw: 0.1, half: [0.6, 0.35, 0.02] }, tex([0.45, 0.28, 0.14], [0.7, 0.5, 0.3], 0.15, Pattern::Noise)),
        obj("table ball", Solid::Sphere { center: [-0.55, 0.35, 0.84], radius: 0.08 }, tex([0.1, 0.35, 0.7], [0.9, 0.9, 0.95], 0.04, Pattern::Checker3)),
        obj("vase", Solid::Cylinder { center: [0.05, 0.2, 0.88], radius: 0.05, half_height: 0.12 }, tex([0.1, 0.5, 0.3], [0.85, 0.9, 0.75], 0.03, Pattern::Stripes)),
        obj("cube", Solid::Box { center: [0.2, 0.47, 0.82], yaw: 0.5, half: [0.06; 3] }, tex([0.8, 0.15, 0.1], [0.95, 0.85, 0.2], 0.02, Pattern::Checker3)),
        obj("cabinet", Solid::Box { center: [-1.6, -1.3, 0.45], yaw: 0.0, half: [0.5, 0.25, 0.45] }, tex([0.62, 0.64, 0.66], [0.62, 0.64, 0.66], 1.0, Pattern::Plain)),
        obj("shelf", Solid::Box { center: [1.3, 1.6, 0.8], yaw: 0.0, half: [0.6, 0.18, 0.8] }, tex([0.2, 0.15, 0.1], [0.85, 0.75, 0.55], 0.08, Pattern::Checker3)),
        obj("ball", Solid::Sphere { center: [0.6, 1.0, 0.18], radius: 0.18 }, tex([0.9, 0.5, 0.05], [0.2, 0.2, 0.2], 0.07, Pattern::Checker3)),
        obj("bin", Solid::Cylinder { center: [-1.5, 1.0, 0.2], radius: 0.14, half_height: 0.2 }, tex([0.3, 0.3, 0.35], [0.6, 0.65, 0.7], 0.1, Pattern::Noise)),
        obj("lamp base", Solid::Cylinder { center: [1.9, 0.3, 0.015], radius: 0.16, half_height: 0.015 }, tex([0.15, 0.15, 0.15], [0.3, 0.3, 0.3], 0.05, Pattern::Noise)),
        obj("lamp pole", Solid::Cylinder { center: [1.9, 0.3, 0.73], radius: 0.012, half_height: 0.7 }, tex([0.7, 0.7, 0.72], [0.4, 0.4, 0.42], 0.05, Pattern::Stripes)),
        obj("lamp shade", Solid::Sphere { center: [1.9, 0.3, 1.55], radius: 0.12 }, tex([0.95, 0.9, 0.75], [0.8, 0.7, 0.5], 0.05, Pattern::Noise)),
    ];
    // the table's legs: thin cylinders from the floor to the top's underside, 6 cm in from its corners
    let (c, s) = (0.1f64.cos(), 0.1f64.sin());
    for (n, (sx, sy)) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)].into_iter().enumerate() {
        let (lx, ly) = (sx * 0.54, sy * 0.29);
        let center = [ROOM_TABLE[0] + c * lx - s * ly, ROOM_TABLE[1] + s * lx + c * ly, 0.36];
        objects.push(obj(&format!("table leg {}", n + 1), Solid::Cylinder { center, radius: 0.022, half_height: 0.36 }, tex([0.25, 0.2, 0.15], [0.4, 0.3, 0.2], 0.05, Pattern::Noise)));
    }
    Scene { objects, support: Some(0) }.translated(ROOM_ORIGIN)
}

/// The centre of [`room_scene`]'s table top (x, y relative to [`ROOM_ORIGIN`]; the top is at
/// height 0.76).
pub const ROOM_TABLE: [f64; 2] = [-0.2, 0.3];

/// A handheld camera: a smooth [`Orbit`] plus a small, smooth shake (three incommensurate waves
/// per axis) of the camera position (`shake` metres) and of the point it looks at
/// (`look_shake` metres), as a hand holding a camera moves it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Handheld {
    pub orbit: Orbit,
    pub shake: f64,
    pub look_shake: f64,
}

impl Handheld {
    /// The same arc without the orbit's wobbles and the shake: a steady camera, for short
    /// sequences (the wobbles run their cycles over the whole path, so over a few frames they
    /// would jump).
    pub fn steady(self) -> Handheld {
        Handheld { orbit: Orbit { radius_wobble: 0.0, height_wobble: 0.0, look_wobble: 0.0, ..self.orbit }, shake: 0.0, look_shake: 0.0 }
    }

    pub fn pose(&self, s: f64) -> Result<Pose> {
        let base = self.orbit.pose(s)?;
        let tau = 2.0 * std::f64::consts::PI;
        let wave = |ph: f64| ((tau * 2.3 * s + ph).sin() + 0.6 * (tau * 5.1 * s + 2.0 * ph).sin() + 0.3 * (tau * 9.7 * s + 3.0 * ph).sin()) / 1.9;
        let eye = add(base.t, [self.shake * wave(0.3), self.shake * wave(1.9), self.shake * wave(4.1)]);
        let fwd = base.rotate([0.0, 0.0, 1.0]);
        let dist = norm(sub(self.orbit.target, base.t));
        let target = add(add(base.t, scale(fwd, dist)), [self.look_shake * wave(2.7), self.look_shake * wave(5.3), self.look_shake * wave(0.9)]);
        look_at(eye, target, [0.0, 0.0, 1.0])
    }

    /// `frames` poses evenly along the path, timestamped at `fps` from `t0` (microseconds).
    pub fn poses(&self, frames: usize, fps: f64, t0: f64) -> Result<Vec<StampedPose>> {
        (0..frames)
            .map(|i| {
                let s = if frames > 1 { i as f64 / (frames - 1) as f64 } else { 0.0 };
                Ok(StampedPose { timestamp: ((t0 + i as f64 / fps) * 1e6).round() / 1e6, pose: self.pose(s)? })
            })
            .collect()
    }
}

/// The default path through [`room_scene`]: a `sweep` (radians) of an arc 1.5 m around the
/// table at 1.45-1.6 m height (a standing person's camera), looking at the table, with a 1 cm
/// shake. The table is then 1.1-2 m away and the walls 2-4 m.
pub fn room_path(sweep: f64) -> Handheld {
    let target = add(ROOM_ORIGIN, [ROOM_TABLE[0], ROOM_TABLE[1], 0.76]);
    Handheld {
        orbit: Orbit {
            target,
            radius: 1.5,
            radius_wobble: 0.08,
            height: 0.75,
            height_wobble: 0.05,
            start: -1.75 - sweep / 2.0 + 0.35,
            sweep,
            look_wobble: 0.05,
        },
        shake: 0.01,
        look_shake: 0.02,
    }
}

/// What [`write_stereo_sequence`] wrote (also `synthetic.json` in the folder).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StereoSequenceInfo {
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub baseline_m: f64,
    pub render: StereoRender,
    pub objects: Vec<String>,
    pub gt_mesh: String,
    pub gt_triangles: usize,
    pub gt_error_bound_m: f64,
    /// Depth and disparity over all frames' hit pixels: smallest, largest, and the 1st / 99th
    /// percentiles.
    pub depth_m: [f64; 4],
    pub disparity_px: [f64; 4],
    /// Share of the hit pixels occluded in the right view (or outside it).
    pub occluded_fraction: f64,
    /// Share of pixels with a hit.
    pub valid_fraction: f64,
}

/// Renders `poses` of `scene` as a rectified stereo video with intrinsics `k` and `baseline`
/// and writes the folder `drnet-wgpu reconstruct` reads ([`super::sequence`]): `left/` and
/// `right/` (8-bit PNG, `NNNNNN.png`), `camera.txt` (with the baseline), `poses.txt` (TUM, the
/// left camera), and the ground truth: `gt/depth/NNNNNN.pfm` (z in metres, inf where nothing
/// is hit), `gt/disparity/NNNNNN.pfm` (pixels, inf where none), `gt/occlusion/NNNNNN.png` (255
/// where the right camera does not see the point), `gt/normal/NNNNNN.pfm` (camera-frame unit
/// normals, 3 channels, NaN where none), `gt_mesh.ply` (tessellated within `tolerance` metres)
/// and `synthetic.json`. `progress(done, total)` after each frame.
#[allow(clippy::too_many_arguments)]
pub fn write_stereo_sequence(
    dir: impl AsRef<Path>,
    scene: &Scene,
    k: &Intrinsics,
    baseline: f64,
    poses: &[StampedPose],
    opts: &StereoRender,
    tolerance: f64,
    mut progress: impl FnMut(usize, usize),
) -> Result<StereoSequenceInfo> {
    use crate::io::disparity::{write_pfm, PfmImage};
    let dir = dir.as_ref();
    k.validate()?;
    scene.validate()?;
    if poses.is_empty() {
        return Err(Error::InvalidArgument("a sequence needs at least one pose".into()));
    }
    if !(baseline.is_finite() && baseline > 0.0) {
        return Err(Error::InvalidArgument(format!("baseline {baseline}: must be positive")));
    }
    let io = |p: &Path, e: std::io::Error| Error::Io { path: p.to_path_buf(), source: e };
    for sub in ["left", "right", "gt/depth", "gt/disparity", "gt/occlusion", "gt/normal"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| io(&dir.join(sub), e))?;
    }
    let gt = scene.ground_truth_mesh(tolerance, 0.05)?;
    write_mesh_ply(dir.join("gt_mesh.ply"), &gt.mesh, PlyFormat::BinaryLittleEndian)?;
    let (w, h) = (k.width as usize, k.height as usize);
    let (mut depths, mut disps) = (Vec::new(), Vec::new());
    let mut occluded = 0usize;
    let to8 = |img: &RgbImage| -> Vec<u8> { img.data.iter().map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect() };
    let inf_for_zero = |v: &[f32]| -> Vec<f32> { v.iter().map(|&x| if x > 0.0 { x } else { f32::INFINITY }).collect() };
    for (i, sp) in poses.iter().enumerate() {
        let f = scene.render_stereo(k, baseline, &sp.pose, opts, i as u64);
        let name = format!("{i:06}");
        write_rgb8_png(dir.join("left").join(format!("{name}.png")), w, h, &to8(&f.left.color))?;
        write_rgb8_png(dir.join("right").join(format!("{name}.png")), w, h, &to8(&f.right))?;
        let pfm = |data: Vec<f32>, channels| PfmImage { width: w, height: h, channels, data };
        write_pfm(dir.join("gt/depth").join(format!("{name}.pfm")), &pfm(inf_for_zero(&f.left.depth.data), 1))?;
        write_pfm(dir.join("gt/disparity").join(format!("{name}.pfm")), &pfm(inf_for_zero(&f.disparity.data), 1))?;
        write_pfm(dir.join("gt/normal").join(format!("{name}.pfm")), &pfm(f.left.normal.iter().flatten().copied().collect(), 3))?;
        let occ: Vec<u8> = f.occlusion.iter().flat_map(|&o| [o * 255; 3]).collect();
        write_rgb8_png(dir.join("gt/occlusion").join(format!("{name}.png")), w, h, &occ)?;
        for (j, &z) in f.left.depth.data.iter().enumerate() {
            if z > 0.0 {
                depths.push(z as f64);
                disps.push(f.disparity.data[j] as f64);
                occluded += f.occlusion[j] as usize;
            }
        }
        progress(i + 1, poses.len());
    }
    write_tum(dir.join("poses.txt"), poses)?;
    write_camera_file(dir.join("camera.txt"), &CameraFile { intrinsics: *k, depth_scale: super::camera::DEFAULT_DEPTH_SCALE, baseline: Some(baseline) })?;
    let stats = |v: &mut Vec<f64>| -> [f64; 4] {
        if v.is_empty() {
            return [0.0; 4];
        }
        v.sort_by(f64::total_cmp);
        let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
        [v[0], v[v.len() - 1], q(0.01), q(0.99)]
    };
    let hits = depths.len();
    let info = StereoSequenceInfo {
        frames: poses.len(),
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        baseline_m: baseline,
        render: *opts,
        objects: scene.objects.iter().map(|o| o.name.clone()).collect(),
        gt_mesh: "gt_mesh.ply".into(),
        gt_triangles: gt.mesh.triangle_count(),
        gt_error_bound_m: gt.error_bound,
        depth_m: stats(&mut depths),
        disparity_px: stats(&mut disps),
        occluded_fraction: occluded as f64 / hits.max(1) as f64,
        valid_fraction: hits as f64 / (poses.len() * w * h) as f64,
    };
    let json = serde_json::to_string_pretty(&info).map_err(|e| Error::InvalidArgument(format!("synthetic.json: {e}")))?;
    write_bytes_atomic(&dir.join("synthetic.json"), format!("{json}\n").as_bytes())?;
    Ok(info)
}
