//! KinectFusion's depth maps on the CPU: the bilateral filter of a depth map ([`bilateral`]) and
//! a depth map's camera-frame vertex and normal maps ([`vertex_normal`], the normal the cross
//! product of the differences to the lower and right neighbours, towards the camera). The GPU
//! tracker's pyramid kernels compute the same in f32 and in the same order (tested against
//! these); the mesh metrics' normal error ([`crate::fusion::metrics::normal_error`]) uses them.

use crate::fusion::camera::{Camera32, Intrinsics};
use crate::fusion::icp::{IcpParams, Texels};

fn valid_depth(d: f32, p: &IcpParams) -> bool {
    d.is_finite() && d > 0.0 && d >= p.depth_min && d <= p.depth_max
}

/// The bilateral filter of the tracking depth (the tracker's level 0; `shaders/fusion_icp.wgsl`).
pub fn bilateral(depth: &[f32], w: usize, h: usize, p: &IcpParams) -> Vec<f32> {
    let r = p.filter_radius as i32;
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let d0 = depth[y * w + x];
            if !valid_depth(d0, p) {
                continue;
            }
            let ss = p.sigma_space;
            let sd = p.sigma_depth * d0;
            let is2 = 1.0 / (2.0 * ss * ss);
            let id2 = 1.0 / (2.0 * sd * sd);
            let (mut num, mut den) = (0.0f32, 0.0f32);
            for dy in -r..=r {
                let yy = y as i32 + dy;
                if yy < 0 || yy >= h as i32 {
                    continue;
                }
                for dx in -r..=r {
                    let xx = x as i32 + dx;
                    if xx < 0 || xx >= w as i32 {
                        continue;
                    }
                    let d = depth[yy as usize * w + xx as usize];
                    if !valid_depth(d, p) {
                        continue;
                    }
                    let dz = d - d0;
                    let wt = (-((dx * dx + dy * dy) as f32) * is2 - dz * dz * id2).exp();
                    num += wt * d;
                    den += wt;
                }
            }
            out[y * w + x] = num / den;
        }
    }
    out
}

/// A level's vertex and normal maps (texels as the kernel writes them).
pub fn vertex_normal(depth: &[f32], k: &Intrinsics) -> (Texels, Texels) {
    let cam = Camera32::from(k);
    let (w, h) = (cam.width, cam.height);
    let vertex = |x: usize, y: usize| -> [f32; 4] {
        let d = depth[y * w + x];
        if d <= 0.0 {
            return [0.0; 4];
        }
        let rx = (x as f32 - cam.cx) / cam.fx;
        let ry = (y as f32 - cam.cy) / cam.fy;
        [rx * d, ry * d, d, 1.0]
    };
    let mut vs = vec![[0.0f32; 4]; w * h];
    let mut ns = vec![[0.0f32; 4]; w * h];
    for y in 0..h {
        for x in 0..w {
            let v0 = vertex(x, y);
            vs[y * w + x] = v0;
            if v0[3] == 0.0 || x + 1 >= w || y + 1 >= h {
                continue;
            }
            let (vx, vy) = (vertex(x + 1, y), vertex(x, y + 1));
            if vx[3] == 0.0 || vy[3] == 0.0 {
                continue;
            }
            let a = [vy[0] - v0[0], vy[1] - v0[1], vy[2] - v0[2]];
            let b = [vx[0] - v0[0], vx[1] - v0[1], vx[2] - v0[2]];
            let c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
            let len = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
            if len > 0.0 {
                ns[y * w + x] = [c[0] / len, c[1] / len, c[2] / len, 1.0];
            }
        }
    }
    (vs, ns)
}
