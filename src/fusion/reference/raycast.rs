//! Trilinear sampling of the volume and the raycast of depth, vertex, normal and colour maps
//! (the oracle of the GPU volume's raycast kernel).

use crate::error::Result;
use crate::fusion::camera::{rotate, Camera32, Intrinsics, Mat4, Pose};
use crate::fusion::frame::{normalize, RaycastMaps};
use crate::fusion::tsdf::{block_of, local_index, HostVolume, Voxel, BLOCK, BLOCK_EXIT_DIVISOR, STEP_FRACTION};

/// The 8 corners `g0 + (i, j, k)` of the cell at `g0`, in the order `i + 2 j + 4 k`, if all are
/// allocated with weight `> 0`.
fn corners(volume: &HostVolume, g0: [i32; 3]) -> Option<[Voxel; 8]> {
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
pub fn sample(volume: &HostVolume, p: [f32; 3]) -> Option<f32> {
    let (g0, f) = cell_of(p, volume.voxel_size());
    let c = corners(volume, g0)?;
    Some(trilerp(c.map(|c| c.tsdf), f))
}

/// The trilinear colour at `p`, with the same rule as [`sample`].
pub fn sample_color(volume: &HostVolume, p: [f32; 3]) -> Option<[f32; 3]> {
    let (g0, f) = cell_of(p, volume.voxel_size());
    let c = corners(volume, g0)?;
    Some([0, 1, 2].map(|ch| trilerp(c.map(|c| c.color[ch]), f)))
}

/// The tsdf gradient at `p` by central differences one voxel either side: with `p`'s cell `g0`
/// and fractions `f` ([`sample`]'s), per axis `F(g0 + e, f) - F(g0 - e, f)`, the trilinear tsdf
/// of the neighbouring cells along the axis at `p`'s fractions (`F(p + v e) - F(p - v e)` up to
/// the rounding of `p +- v`), unscaled, normalised; `None` unless the 6 cells' corners are all
/// observed and the gradient is not 0. It points towards positive tsdf (free space). The six
/// cells share corners (32 distinct), which the GPU kernel loads once each.
pub fn gradient_normal(volume: &HostVolume, p: [f32; 3]) -> Option<[f32; 3]> {
    let (g0, f) = cell_of(p, volume.voxel_size());
    let mut g = [0.0f32; 3];
    for (a, ga) in g.iter_mut().enumerate() {
        let (mut hi, mut lo) = (g0, g0);
        hi[a] += 1;
        lo[a] -= 1;
        let cell = |g| corners(volume, g).map(|c| trilerp(c.map(|c| c.tsdf), f));
        *ga = cell(hi)? - cell(lo)?;
    }
    normalize(g)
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
pub fn raycast_pixel(volume: &HostVolume, cam: &Camera32, t_wc: &Mat4, u: f32, v: f32) -> Option<Hit> {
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

/// Raycasts the volume from `pose` (camera-to-world) with [`raycast_pixel`] at every pixel
/// centre.
pub fn raycast(volume: &HostVolume, k: &Intrinsics, pose: &Pose) -> Result<RaycastMaps> {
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
