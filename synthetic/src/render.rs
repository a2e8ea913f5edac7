//! Rendering: exact depth, colour and normals of a view ([`Scene::render`]) and shaded, noisy
//! stereo pairs with exact disparity and occlusion ([`Scene::render_stereo`]).

use drnet_wgpu::fusion::camera::{Intrinsics, Pose};
use drnet_wgpu::fusion::geom::{add, dot, normalize, scale, sub, SplitMix64, V3};
use drnet_wgpu::io::{FloatMap, RgbImage};
use serde::Serialize;

use crate::scene::Scene;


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

impl Scene {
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
fn gauss(rng: &mut SplitMix64) -> f64 {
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
        let mut rng = SplitMix64(seed);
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
