//! The scene: analytic textured solids ([`Solid`], [`Texture`], [`Object`]) and the surface of
//! their union ([`Scene`]) with exact ray intersection, closest point and signed distance.

use drnet_wgpu::error::{Error, Result};
use drnet_wgpu::fusion::geom::{add, dot, norm, normalize, scale, sub, V3};
use serde::Serialize;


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

// ---------------------------------------------------------------------------------- solids

/// `v` turned by `yaw` about z.
pub(crate) fn rz(yaw: f64, v: V3) -> V3 {
    if yaw == 0.0 {
        return v;
    }
    let (s, c) = yaw.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]
}

pub(crate) fn e(k: usize) -> V3 {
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

    pub(crate) fn bottom(&self) -> f64 {
        match *self {
            Solid::Box { center, half, .. } | Solid::Room { center, half, .. } => center[2] - half[2],
            Solid::Sphere { center, radius } => center[2] - radius,
            Solid::Cylinder { center, half_height, .. } => center[2] - half_height,
        }
    }

    pub(crate) fn check(&self) -> std::result::Result<(), String> {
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
pub(crate) enum Hole {
    /// A rectangle turned by `yaw` relative to the patch's axes.
    Rect { c: [f64; 2], yaw: f64, half: [f64; 2] },
    Disc { c: [f64; 2], r: f64 },
}

impl Hole {
    pub(crate) fn contains(&self, a: f64, b: f64) -> bool {
        match *self {
            Hole::Rect { c, yaw, half } => {
                let q = rz(-yaw, [a - c[0], b - c[1], 0.0]);
                q[0].abs() < half[0] && q[1].abs() < half[1]
            }
            Hole::Disc { c, r } => (a - c[0]).powi(2) + (b - c[1]).powi(2) < r * r,
        }
    }

    /// The point of the hole's outline nearest to `(a, b)`, a point inside the hole.
    pub(crate) fn nearest_outline(&self, a: f64, b: f64) -> [f64; 2] {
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
pub(crate) enum Patch {
    /// Rectangle `c + a u + b v`, |a| <= hu, |b| <= hv, outward normal `n = u x v`, less holes.
    Rect { c: V3, u: V3, v: V3, n: V3, hu: f64, hv: f64, holes: Vec<Hole>, object: usize },
    /// A horizontal disc (cylinder cap), normal +z or -z.
    Disc { c: V3, n: V3, r: f64, object: usize },
    /// The side of an upright cylinder.
    CylSide { c: V3, r: f64, hh: f64, object: usize },
    Sphere { c: V3, r: f64, object: usize },
}

impl Patch {
    pub(crate) fn object(&self) -> usize {
        match self {
            Patch::Rect { object, .. } | Patch::Disc { object, .. } | Patch::CylSide { object, .. } | Patch::Sphere { object, .. } => *object,
        }
    }

    /// The closest point and the normal there.
    pub(crate) fn closest(&self, p: V3) -> (V3, V3) {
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
    pub(crate) fn rests(&self, i: usize) -> bool {
        let Some(s) = self.support else { return false };
        let top = match self.objects[s].solid {
            Solid::Box { center, half, .. } => center[2] + half[2],
            Solid::Room { center, half, .. } => center[2] - half[2],
            _ => return false,
        };
        i != s && (self.objects[i].solid.bottom() - top).abs() < 1e-9
    }

    /// The scene surface as analytic patches.
    pub(crate) fn patches(&self) -> Vec<Patch> {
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
    pub(crate) fn footprints(&self, s: usize, c: V3, u: V3, v: V3, yaw: f64) -> Vec<Hole> {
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
