//! Trilinear sampling of the volume, raycasting (depth, vertex and normal maps) and a shaded
//! preview.

use std::path::Path;

use crate::error::Result;
use crate::fusion::{block_of, Intrinsics, Pose, BLOCK};

use super::volume::{local_index, Volume, Voxel};
use super::{rotate, Camera32, Mat4};

/// A free-space step is `max(v, STEP_FRACTION * F * mu)` (`F` the sampled tsdf, `F * mu` the
/// distance to the surface it predicts).
pub const STEP_FRACTION: f32 = 0.8;
/// After leaving an unallocated block's cells the ray moves on by `v / BLOCK_EXIT_DIVISOR`
/// past the exit point, so the next sample is inside the next block's cells.
pub const BLOCK_EXIT_DIVISOR: f32 = 16.0;

/// The 8 corners `g0 + (i, j, k)` of the cell at `g0`, in the order `i + 2 j + 4 k`, if all are
/// allocated with weight `> 0`.
fn corners(volume: &Volume, g0: [i32; 3]) -> Option<[Voxel; 8]> {
    let mut out = [Voxel::EMPTY; 8];
    let k = block_of(g0);
    let l = [g0[0] - BLOCK * k[0], g0[1] - BLOCK * k[1], g0[2] - BLOCK * k[2]];
    if l.iter().all(|&x| x < BLOCK - 1) {
        // the whole cell lies in one block: one lookup
        let b = volume.block(k)?;
        for (c, o) in out.iter_mut().enumerate() {
            *o = b.voxels[local_index([g0[0] + (c & 1) as i32, g0[1] + ((c >> 1) & 1) as i32, g0[2] + (c >> 2) as i32])];
        }
    } else {
        for (c, o) in out.iter_mut().enumerate() {
            *o = *volume.voxel([g0[0] + (c & 1) as i32, g0[1] + ((c >> 1) & 1) as i32, g0[2] + (c >> 2) as i32])?;
        }
    }
    out.iter().all(|c| c.weight > 0.0).then_some(out)
}

/// Trilinear interpolation of corner values (order `i + 2 j + 4 k`) at fractions `f`: along x
/// first, then y, then z, each as `a * (1 - f) + b * f`.
#[inline]
pub fn trilerp(c: [f32; 8], f: [f32; 3]) -> f32 {
    let lerp = |a: f32, b: f32, t: f32| a * (1.0 - t) + b * t;
    let c00 = lerp(c[0], c[1], f[0]);
    let c10 = lerp(c[2], c[3], f[0]);
    let c01 = lerp(c[4], c[5], f[0]);
    let c11 = lerp(c[6], c[7], f[0]);
    lerp(lerp(c00, c10, f[1]), lerp(c01, c11, f[1]), f[2])
}

/// The cell and fractions of world point `p`: `q = p / v`, `g0 = floor(q)`, `f = q - g0`.
#[inline]
fn cell_of(p: [f32; 3], v: f32) -> ([i32; 3], [f32; 3]) {
    let q = p.map(|x| x / v);
    let g0 = q.map(|x| x.floor());
    ([g0[0] as i32, g0[1] as i32, g0[2] as i32], [q[0] - g0[0], q[1] - g0[1], q[2] - g0[2]])
}

/// The trilinear tsdf at world point `p`, `None` (unknown) unless the 8 voxels of its cell are
/// allocated with weight `> 0`.
pub fn sample(volume: &Volume, p: [f32; 3]) -> Option<f32> {
    let (g0, f) = cell_of(p, volume.voxel_size());
    let c = corners(volume, g0)?;
    Some(trilerp(c.map(|c| c.tsdf), f))
}

/// The trilinear colour at `p`, with the same rule as [`sample`].
pub fn sample_color(volume: &Volume, p: [f32; 3]) -> Option<[f32; 3]> {
    let (g0, f) = cell_of(p, volume.voxel_size());
    let c = corners(volume, g0)?;
    Some([0, 1, 2].map(|ch| trilerp(c.map(|c| c.color[ch]), f)))
}

/// The tsdf gradient at `p` by central differences: per axis `F(p + v e) - F(p - v e)`
/// (unscaled), normalised; `None` unless all 6 samples are known and the gradient is not 0.
/// It points towards positive tsdf (free space).
pub fn gradient_normal(volume: &Volume, p: [f32; 3]) -> Option<[f32; 3]> {
    let v = volume.voxel_size();
    let mut g = [0.0f32; 3];
    for (a, ga) in g.iter_mut().enumerate() {
        let (mut hi, mut lo) = (p, p);
        hi[a] += v;
        lo[a] -= v;
        *ga = sample(volume, hi)? - sample(volume, lo)?;
    }
    normalize(g)
}

#[inline]
fn normalize(g: [f32; 3]) -> Option<[f32; 3]> {
    let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    (n > 0.0 && n.is_finite()).then(|| [g[0] / n, g[1] / n, g[2] / n])
}

/// A ray's first surface crossing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter (metres along the unit direction) of the crossing.
    pub t: f32,
    /// Camera-frame depth `t / |ray_c|`.
    pub depth: f32,
    /// World point `o + t * dir`.
    pub vertex: [f32; 3],
    /// [`gradient_normal`] at the vertex, when known.
    pub normal: Option<[f32; 3]>,
}

/// Marches one pixel's ray. The rule (the GPU kernel mirrors it; f32, in this order):
///
/// * `r = ((u - cx) / fx, (v - cy) / fy, 1)`, `n = sqrt(r.x^2 + r.y^2 + 1)`, `dir = R_wc r / n`
///   (each component divided by `n`), `o` = the translation column of `T_wc`.
/// * `t = depth_min * n`, `t_end = depth_max * n`; `prev` = none. While `t <= t_end`:
///   * `p = o + t * dir` (per axis `o + t * dir`); `g0 = floor(p / v)`, `k = floor_div(g0, 8)`.
///   * **Unallocated block** `k`: no sample of the cells of block `k` can be known (`g0`
///     itself is missing), so skip them: `prev` = none; per axis with `dir != 0`,
///     `b = (k + 1) * 8 * v` if `dir > 0` else `k * 8 * v` (computed as
///     `((k + s) * 8) as f32 * v`), `t_a = (b - o) / dir`; `t_exit = min_a t_a`;
///     `t = max(t_exit, t) + v / 16`; next iteration.
///   * Otherwise `F` = [`sample`]`(p)`. **Unknown**: `prev` = none, `t += v`.
///   * **Known**: if `prev = (t_p, F_p)` with `F_p > 0` and `F <= 0`: hit at
///     `t* = t_p + (t - t_p) * F_p / (F_p - F)`, stop. Else `prev = (t, F)` and
///     `t += max(v, 0.8 * F * mu)` if `F > 0`, `t += v` if `F <= 0`.
/// * No hit when `t` passes `t_end`. A `-` to `+` crossing (a surface seen from behind) is not
///   a hit, and neither is a first known sample `<= 0` (the march goes on past it).
///
/// Every iteration moves `t` forward by at least `v / 16`, so the loop ends. Where `F * mu` is
/// the distance along the ray (rays of the camera that integrated the band), a step of
/// `0.8 F mu` leaves `0.2 F mu` in front of the surface, so only a `v` step can cross it: the
/// two samples bracketing a hit are at most `v` apart, within `v` of the surface, and their
/// cells' voxels within `v + sqrt(3) v < mu` of it (unclamped) when `mu >= 2.8 v`. Seen from
/// elsewhere the band can be thinner along the ray than `0.8 mu`, and a thin surface can be
/// stepped over, as in every TSDF raycaster; the rule trades that for speed in free space.
pub fn raycast_pixel(volume: &Volume, cam: &Camera32, t_wc: &Mat4, u: f32, v: f32) -> Option<Hit> {
    let p = volume.params();
    let (vs, mu) = (p.voxel_size, p.truncation);
    let r = cam.ray(u, v);
    let n = (r[0] * r[0] + r[1] * r[1] + 1.0).sqrt();
    let dw = rotate(t_wc, r);
    let dir = [dw[0] / n, dw[1] / n, dw[2] / n];
    let o = [t_wc[0][3], t_wc[1][3], t_wc[2][3]];
    let mut t = p.depth_min * n;
    let t_end = p.depth_max * n;
    let mut prev: Option<(f32, f32)> = None;
    while t <= t_end {
        let x = [o[0] + t * dir[0], o[1] + t * dir[1], o[2] + t * dir[2]];
        let (g0, _) = cell_of(x, vs);
        let k = block_of(g0);
        if !volume.contains_block(k) {
            prev = None;
            let mut t_exit = f32::INFINITY;
            for a in 0..3 {
                if dir[a] != 0.0 {
                    let s = (dir[a] > 0.0) as i32;
                    let b = ((k[a] + s) * BLOCK) as f32 * vs;
                    t_exit = t_exit.min((b - o[a]) / dir[a]);
                }
            }
            t = t_exit.max(t) + vs / BLOCK_EXIT_DIVISOR;
            continue;
        }
        let Some(f) = sample(volume, x) else {
            prev = None;
            t += vs;
            continue;
        };
        if let Some((tp, fp)) = prev {
            if fp > 0.0 && f <= 0.0 {
                let ts = tp + (t - tp) * fp / (fp - f);
                let vertex = [o[0] + ts * dir[0], o[1] + ts * dir[1], o[2] + ts * dir[2]];
                return Some(Hit { t: ts, depth: ts / n, vertex, normal: gradient_normal(volume, vertex) });
            }
        }
        prev = Some((t, f));
        t += if f > 0.0 { vs.max(STEP_FRACTION * f * mu) } else { vs };
    }
    None
}

/// A raycast view: per pixel (row-major), depth (camera z, 0 = no hit), world vertex, world
/// normal (NaN when no hit or unknown) and the trilinear colour at the vertex (NaN when no
/// hit or unknown).
#[derive(Clone, Debug, PartialEq)]
pub struct RaycastMaps {
    pub width: usize,
    pub height: usize,
    /// The camera centre (world), for shading.
    pub origin: [f32; 3],
    pub depth: Vec<f32>,
    pub vertices: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub colors: Vec<[f32; 3]>,
}

/// Raycasts the volume from `pose` (camera-to-world) with [`raycast_pixel`] at every pixel
/// centre.
pub fn raycast(volume: &Volume, k: &Intrinsics, pose: &Pose) -> Result<RaycastMaps> {
    k.validate()?;
    pose.validate()?;
    let cam = Camera32::from(k);
    let t_wc = pose.matrix_f32();
    let n = cam.width * cam.height;
    let nan = [f32::NAN; 3];
    let mut maps = RaycastMaps {
        width: cam.width,
        height: cam.height,
        origin: [t_wc[0][3], t_wc[1][3], t_wc[2][3]],
        depth: vec![0.0; n],
        vertices: vec![nan; n],
        normals: vec![nan; n],
        colors: vec![nan; n],
    };
    for row in 0..cam.height {
        for col in 0..cam.width {
            if let Some(hit) = raycast_pixel(volume, &cam, &t_wc, col as f32, row as f32) {
                let i = row * cam.width + col;
                maps.depth[i] = hit.depth;
                maps.vertices[i] = hit.vertex;
                maps.normals[i] = hit.normal.unwrap_or(nan);
                maps.colors[i] = sample_color(volume, hit.vertex).unwrap_or(nan);
            }
        }
    }
    Ok(maps)
}

/// How [`preview`] colours a hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PreviewMode {
    /// Grey Lambertian shading with a light at the camera:
    /// `0.15 + 0.85 * max(0, n . normalize(origin - vertex))`; a hit without a normal gets 0.15.
    Shaded,
    /// The fused colour at the hit (shaded grey where unknown).
    Color,
}

/// An RGB8 image of a raycast (no hit: black). Values are `round(255 * clamp(x, 0, 1))`.
pub fn preview(maps: &RaycastMaps, mode: PreviewMode) -> Vec<u8> {
    let to8 = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    let mut out = vec![0u8; maps.width * maps.height * 3];
    for (i, px) in out.chunks_exact_mut(3).enumerate() {
        if maps.depth[i] <= 0.0 {
            continue;
        }
        let c = maps.colors[i];
        let rgb = if mode == PreviewMode::Color && c.iter().all(|x| x.is_finite()) {
            c
        } else {
            let (n, p, o) = (maps.normals[i], maps.vertices[i], maps.origin);
            let l = normalize([o[0] - p[0], o[1] - p[1], o[2] - p[2]]);
            let s = match (n[0].is_finite(), l) {
                (true, Some(l)) => 0.15 + 0.85 * (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0),
                _ => 0.15,
            };
            [s; 3]
        };
        px.copy_from_slice(&rgb.map(to8));
    }
    out
}

/// Writes [`preview`] as a PNG.
pub fn write_preview_png(path: impl AsRef<Path>, maps: &RaycastMaps, mode: PreviewMode) -> Result<()> {
    crate::io::write_rgb8_png(path, maps.width, maps.height, &preview(maps, mode))
}
